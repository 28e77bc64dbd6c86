"""parse_link_url: what mavutil.mavlink_connection accepts parses; everything else is a ConfigError that says why."""
from __future__ import annotations

import pytest
from pymavlink import mavutil

from neo_flight.config import LinkUrl, parse_link_url
from neo_flight.errors import ConfigError


@pytest.mark.parametrize("url, scheme, host, port", [
    ("udpin:0.0.0.0:14540", "udpin", "0.0.0.0", 14540),
    ("udpout:127.0.0.1:14550", "udpout", "127.0.0.1", 14550),
    ("udp:127.0.0.1:0", "udp", "127.0.0.1", 0),
    ("udpin::14550", "udpin", "", 14550),
    ("udpbcast:192.168.1.255:14550", "udpbcast", "192.168.1.255", 14550),
    ("tcp:localhost:5760", "tcp", "localhost", 5760),
    ("tcpin:127.0.0.1:0", "tcpin", "127.0.0.1", 0),
    ("127.0.0.1:14550", "udp", "127.0.0.1", 14550),  # mavutil: a bare HOST:PORT is udp
    ("gcs.local:14550", "udp", "gcs.local", 14550),
])
def test_network_urls_parse(url, scheme, host, port):
    u = parse_link_url(url)
    assert (u.scheme, u.host, u.port, u.raw) == (scheme, host, port, url)
    assert not u.is_serial and isinstance(u, LinkUrl)


@pytest.mark.parametrize("url, device, baud", [
    ("/dev/ttyACM0", "/dev/ttyACM0", None),
    ("/dev/ttyUSB0,57600", "/dev/ttyUSB0", 57600),
    ("COM3", "COM3", None),
    ("COM12,115200", "COM12", 115200),
])
def test_serial_urls_parse(url, device, baud):
    u = parse_link_url(url)
    assert u.is_serial and (u.device, u.baud, u.host, u.port) == (device, baud, None, None)


@pytest.mark.parametrize("url, says", [
    ("nonsense", "not a known scheme"),
    ("udpout:256.1.1.1:5", "not an IPv4 address"),
    ("udpout:1.2.3.4:0", "out of range 1-65535"),
    ("udpin:1.2.3.4:70000", "out of range 0-65535"),
    ("udpin:1.2.3.4", "expects HOST:PORT"),
    ("udpin:1.2.3.4:", "the port is missing"),
    ("udpin:1.2.3.4:x", "is not a number"),
    ("tcp::5760", "needs a host"),
    ("/dev/ttyUSB0:57600", "after a comma"),
    ("/dev/ttyUSB0,fast", "serial baud"),
    ("udp://1.2.3.4:5", "no '//'"),
    ("http://example.com", "unknown scheme 'http:'"),
    ("udpin:[::1]:5", "expects HOST:PORT"),
    ("udpin:bad_host!:5", "not an IPv4 address or host name"),
    ("", "empty"),
    ("udpin: 1.2.3.4:5", "spaces"),
])
def test_bad_urls_say_why(url, says):
    with pytest.raises(ConfigError) as err:
        parse_link_url(url)
    msg = str(err.value)
    assert says in msg and "udpin:0.0.0.0:14550" in msg  # names the problem and shows what to write


@pytest.mark.parametrize("url", ["udpin:127.0.0.1:0", "udpout:127.0.0.1:14999", "tcpin:127.0.0.1:0"])
def test_accepted_network_urls_open_in_mavutil(url):
    """What we accept, mavutil really opens (real sockets on loopback)."""
    parse_link_url(url)
    conn = mavutil.mavlink_connection(url)
    conn.close()


@pytest.mark.parametrize("url", ["udpin:1.2.3.4:x", "udpin:1.2.3.4", "tcp:127.0.0.1:99999"])
def test_rejected_urls_fail_in_mavutil_too(url):
    """We do not refuse what mavutil could open: these fail there too (with a raw error)."""
    with pytest.raises(Exception):
        mavutil.mavlink_connection(url).close()


def test_out_of_range_octet_is_no_address():
    """256.1.1.1 opens in mavutil (udpout fails only at the first send); the OS agrees it is no IPv4 address."""
    import socket

    with pytest.raises(OSError):
        socket.inet_aton("256.1.1.1")
    with pytest.raises(ConfigError):
        parse_link_url("udpout:256.1.1.1:5")
