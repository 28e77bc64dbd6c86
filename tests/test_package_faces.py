"""Each package's face exports its public names, each the same object as under its old import path; every face
imports first in a fresh interpreter (no import cycle), and the lazy faces do not pull in heavy dependencies."""
from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

#: (face module, name, the module it has always lived in).
FACES = [
    ("neo_flight.perception", "OnnxYoloDetector", "neo_flight.perception.yolo"),
    ("neo_flight.perception", "OnnxDepthModel", "neo_flight.perception.depth"),
    ("neo_flight.perception", "VestDetector", "neo_flight.perception.vest"),
    ("neo_flight.perception", "OnnxReidEmbedder", "neo_flight.perception.reid"),
    ("drivers", "MavlinkLink", "drivers.mavlink"),
    ("drivers", "TelloLink", "drivers.tello"),
    ("drivers", "FlightLink", "drivers.link"),
    ("controllers", "FollowController", "controllers.follow"),
    ("controllers", "VipFilter", "controllers.kalman"),
    ("safety", "Supervisor", "safety.supervisor"),
    ("safety", "HazardZones", "safety.zones"),
]


@pytest.mark.parametrize("face, name, home", FACES)
def test_face_exports_the_same_object_as_its_home_module(face, name, home):
    mod = importlib.import_module(face)
    assert name in mod.__all__
    assert getattr(mod, name) is getattr(importlib.import_module(home), name)


def test_a_face_refuses_unknown_names():
    import drivers
    import neo_flight.perception as perception

    with pytest.raises(AttributeError):
        drivers.NoSuchLink  # noqa: B018
    with pytest.raises(AttributeError):
        perception.NoSuchModel  # noqa: B018


def _fresh(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


@pytest.mark.parametrize("face", sorted({f for f, _, _ in FACES}))
def test_each_face_imports_first_in_a_fresh_interpreter(face):
    names = ", ".join(n for f, n, _ in FACES if f == face)
    assert _fresh(f"from {face} import {names}; print('ok')") == "ok"


def test_the_lazy_faces_do_not_import_pymavlink_or_onnxruntime():
    code = ("import sys; from drivers import TelloLink; import neo_flight.perception.vest; "
            "from neo_flight.perception import VestDetector; "
            "print('pymavlink' in sys.modules, 'onnxruntime' in sys.modules)")
    assert _fresh(code) == "False False"
