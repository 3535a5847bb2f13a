"""MAVSDK-Python 4.x against SITL and autopilot: the paper's helix through ``mission_raw``.

MAVSDK runs in this process on its asyncio API and connects as a ground station with
``udpin://127.0.0.1:<gcs_port>``, where the autopilot sends its heartbeats (see
``mavsdk_driver``). Every MAVSDK call is bounded, so a vehicle that does not answer fails the
test in seconds instead of blocking it.
"""

from __future__ import annotations

import asyncio
import math
import struct
import time

from mavsdk_driver import Station, from_raw, to_raw, within

from airship.mission import geodesy as geo
from airship.mission.items import MissionItem
from airship.mission.wpl import helix_mission

HOME = geo.Home(0.0, 0.0, 0.0)
FLOATS = ("param1", "param2", "param3", "param4", "z")
EXACT_RAW = ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type")
EXACT = ("command", "frame", "x", "y", "autocontinue")


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def same_float(got: float, want: float) -> bool:
    """Equal as MAVLink's float32 carries ``want``; NaN equals NaN."""
    w = f32(want)
    return got == w or (math.isnan(got) and math.isnan(w))


def assert_same_raw(got, sent) -> None:
    """MAVSDK's download is what MAVSDK uploaded, field by field (float32 for the floats)."""
    assert len(got) == len(sent), (len(got), len(sent))
    for a, b in zip(got, sent, strict=True):
        for name in EXACT_RAW:
            assert getattr(a, name) == getattr(b, name), (name, str(a), str(b))
        for name in FLOATS:
            assert same_float(getattr(a, name), getattr(b, name)), (name, str(a), str(b))


def assert_same_items(got: list[MissionItem], want: list[MissionItem]) -> None:
    assert len(got) == len(want), (len(got), len(want))
    for i, (a, b) in enumerate(zip(got, want, strict=True)):
        for name in EXACT:
            assert getattr(a, name) == getattr(b, name), (i, name, a, b)
        for name in FLOATS:
            assert same_float(getattr(a, name), getattr(b, name)), (i, name, a, b)


def test_mavsdk_mission_raw_uploads_and_downloads_the_helix(rig):
    t0 = time.monotonic()
    r = rig(scenario="nominal")
    missions = {form: helix_mission(HOME, form=form, turns=1) for form in ("waypoints", "loiter")}
    # What the items hold: a speed change, then positions whose yaw (param4) is NaN, "unchanged".
    assert len(missions["waypoints"]) == 39 and len(missions["loiter"]) == 3
    assert all(math.isnan(it.param4) for it in missions["waypoints"][1:])

    async def session():
        async with Station(f"udpin://127.0.0.1:{r.gcs_port}", r.dir / "mavsdk.log") as gs:
            system = await gs.autopilot(10.0)
            mission = gs.mission_raw(system)
            # Waypoints first, then the loiter form over it: the second upload replaces the
            # 39 items by 3, which a stale item would show.
            for form, items in missions.items():
                sent = to_raw(items)
                await within(mission.upload_mission(sent), 8.0, f"upload of the {form} helix",
                             cancel=mission.cancel_mission_upload)
                got = await within(mission.download_mission(), 8.0,
                                   f"download of the {form} helix",
                                   cancel=mission.cancel_mission_download)
                assert_same_raw(got, sent)
                assert_same_items([from_raw(x) for x in got], items)
                if form == "waypoints":
                    assert all(math.isnan(x.param4) for x in got[1:])
                # Our own client (system 255) sees the same mission in the vehicle.
                held = await within(asyncio.to_thread(r.ground.mission_download, 3.0), 8.0,
                                    f"our client's download of the {form} helix")
                assert_same_items(held, items)

    asyncio.run(session())
    assert time.monotonic() - t0 < 60.0
