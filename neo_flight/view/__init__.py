"""The ground view: a live web page for the safety pilot and the companion (see server.py for the routes).

`LiveFeed` is what the mission publishes into, `ReplayFeed` plays a flight log, `ViewServer`
serves either on its own thread. Only the composition root (neo_flight/app/commands) wires it in.
"""
from neo_flight.view.options import ViewError, ViewOptions, parse_view_address
from neo_flight.view.replay_feed import ReplayFeed
from neo_flight.view.server import ViewServer
from neo_flight.view.snapshot import LiveFeed, SnapshotBox

__all__ = ["LiveFeed", "ReplayFeed", "SnapshotBox", "ViewServer", "ViewError", "ViewOptions", "parse_view_address"]
