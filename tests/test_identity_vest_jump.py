"""VipIdentity: a far vest held by a near stranger's box is not the VIP's, though that box sits where the VIP was.

The frame is `second_vest` seed 2 (realistic profile) at t = 23.64 s, boxes as logged: the VIP's vest is hidden
by the stranger crossing 1.3 m in front of the drone; the only vest seen is the second stranger's, 5 m away, and
it lies inside the crossing stranger's big person box, which overlaps the VIP's last person box. Judged by that
person box alone the candidate fitted the VIP's track, and the mission followed it for a frame.
"""
from __future__ import annotations

from neo_flight.config import FlightConfig
from neo_flight.pipeline_identity import VipIdentity, VipTrack
from neo_flight.types import Box, Detection, Frame

VIP_VEST = Box(426, 388, 527, 556)
VIP_PERSON = Box(424, 330, 536, 720)


def _identity() -> VipIdentity:
    ident = VipIdentity(FlightConfig().models)
    ident.track = VipTrack(VIP_VEST, VIP_PERSON, 0.0)
    ident.ever_tracked = True
    return ident


def test_far_vest_inside_a_near_strangers_box_is_ambiguous():
    far_vest = Detection(Box(615, 369, 651, 436), "vip_vest", 0.9)
    near_stranger = Detection(Box(445, 283, 649, 720), "person", 0.9)
    who = _identity().identify(Frame(None, 0.1, 3), [far_vest], [near_stranger])
    assert who.ambiguous and "jumps" in who.reason


def test_the_vips_own_vest_a_few_pixels_on_is_still_the_vip():
    vest = Detection(Box(431, 392, 532, 559), "vip_vest", 0.9)
    person = Detection(Box(428, 333, 540, 720), "person", 0.9)
    who = _identity().identify(Frame(None, 0.1, 3), [vest], [person])
    assert not who.ambiguous and who.vest is vest and who.person is person
