"""``airship fly``: one flight of the paper's helix through SITL and autopilot processes.

1. start the autopilot and the SITL (lockstep) on free ports, and a Zenoh recorder;
2. over MAVLink, as a ground station would: set the controller's parameter set with
   PARAM_SET, upload the helix with the mission protocol, switch to AUTO and arm (the SITL
   holds the scenario's initial state until the vehicle arms, so t = 0 is the arming);
3. follow the flight (progress bar on simulated time), keeping a MAVLink ``.tlog`` of what the
   vehicle sent;
4. stop the processes, and from the recorded telemetry write ``metrics.json`` (the fields of
   ``airship compare``), the figures and ``report.md``.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from airship.io import mavlink as mav
from airship.mission import geodesy as geo
from airship.mission import wpl as missionfile
from airship.physics import vehicle as V
from autopilot.flight.vehicle import AUTO
from params import table

d = mav.dialect
SITL_MAX_WALL = 3600.0  # s: a lockstep flight that takes longer than this is stuck


def holdable_scale(vehicle: str) -> float:
    """The largest disturbance scale of eq. (62) the vehicle holds on the helix at the
    guidance attitude (``airship authority``; the bracket's lower end at a 1e-3 tolerance,
    as in docs/results.md: 0.0127 for ``paper-dt``)."""
    from airship.analysis.authority import largest_scale
    from sitl.environment import PAPER_DISTURBANCE

    return round(largest_scale(V.get_profile(vehicle), PAPER_DISTURBANCE, tol=1e-3), 4)


def _progress(t: float, total: float, wall: float) -> None:
    if not sys.stderr.isatty():
        return
    frac = min(1.0, max(0.0, t / total))
    bar = "#" * int(30 * frac)
    sys.stderr.write(f"\r  flying [{bar:<30}] {t:6.0f}/{total:.0f} s  {t / max(wall, 1e-9):5.1f}x")
    sys.stderr.flush()


def run_fly(scenario: str, controller: str, vehicle: str = "paper-dt", duration: float = 600.0,
            speedup: float | None = None, out: str = "out/fly",
            disturbance_scale: float | None = None, form: str = "loiter",
            seed: int | None = None, quiet: bool = False) -> dict:
    """Fly once; returns the metrics (also written to ``OUT/metrics.json``)."""
    from gcs_tools.studies.metrics import metrics
    from gcs_tools.studies.plots import write_figures
    from gcs_tools.rig import SitlRig, last_json, wait_ready
    from gcs_tools.ground.record import RecordedFlight

    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    if disturbance_scale is None:
        disturbance_scale = holdable_scale(vehicle) if scenario != "nominal" else 0.0
    values = table.load_set(controller)
    home = geo.Home(values["HOME_LAT"], values["HOME_LON"], values["HOME_ALT"])
    # One turn more than the flight: the mission then never brakes to its end point inside
    # the flight (braking from 20 m/s at MIS_ACC_LON takes 400 s and 4 km).
    items = missionfile.helix_mission(home, form=form, turns=math.ceil(duration / 300.0) + 1)
    mission_path = outdir / "helix.waypoints"
    missionfile.save_wpl(mission_path, items, home)

    sitl_args = ["--speedup", repr(speedup)] if speedup else []
    if seed is not None:
        sitl_args += ["--seed", str(seed)]
    rig = SitlRig(outdir / "processes", scenario=scenario, disturbance_scale=disturbance_scale,
                  vehicle=vehicle, duration=duration, telemetry=True, sitl_args=sitl_args)
    record_path = outdir / "telemetry.jsonl"
    recorder = None
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    try:
        rig.start_autopilot()
        rig.start_sitl()
        from gcs_tools.ground.client import GroundClient

        g = rig.ground = GroundClient(port=rig.listen_port)
        g.tlog = open(outdir / "flight.tlog", "wb")
        g.wait_heartbeat(60)
        wait_ready(g, 60)
        say(f"fly: vehicle up ({vehicle}, scenario {scenario}, s = {disturbance_scale:g})")
        with open(outdir / "processes" / "record.log", "wb") as log:
            recorder = subprocess.Popen(
                [sys.executable, "-m", "gcs_tools.cli", "record", str(record_path),
                 "--instance", str(rig.instance)], stdout=subprocess.DEVNULL, stderr=log)

        refused = [f"{n}: {why}" for n, v in values.items()
                   if (why := g.param_set(n, float(v))[1])]
        if refused:
            raise RuntimeError("parameters refused: " + "; ".join(refused))
        say(f"fly: {len(values)} parameters of {controller} set over PARAM_SET")
        result = g.mission_upload(items)
        if result != d.MAV_MISSION_ACCEPTED:
            raise RuntimeError(f"mission upload refused ({result}): {g.texts[-3:]}")
        say(f"fly: helix uploaded, {len(items)} items ({form}); {mission_path}")
        ack = g.set_mode(AUTO)
        if ack.result != d.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"AUTO refused: {g.texts[-2:]}")
        _wait_recording(record_path, recorder)  # the recorder hears the mode change first
        ack = g.arm()
        if ack.result != d.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"arming refused: {g.texts[-2:]}")
        say("fly: armed in AUTO")
        t_fly = time.monotonic()
        while rig.sitl.poll() is None:
            g.pump(0.2)
            _progress(g.sim_time, duration, time.monotonic() - t_fly)
            if time.monotonic() - t_fly > SITL_MAX_WALL:
                raise RuntimeError("the flight did not end in time")
        wall_fly = time.monotonic() - t_fly
        if not quiet and sys.stderr.isatty():
            sys.stderr.write("\n")
        reached = list(g.reached)
    finally:
        codes = rig.stop()
        if recorder is not None:
            recorder.send_signal(signal.SIGTERM)
            try:
                recorder.wait(10)
            except subprocess.TimeoutExpired:
                recorder.kill()
        if rig.ground is not None and getattr(rig.ground, "tlog", None):
            rig.ground.tlog.close()
    sitl_stats = last_json(rig.log_text("sitl"))
    ap_stats = last_json(rig.log_text("autopilot"))
    flight = RecordedFlight(record_path, controller=controller, scenario=scenario,
                            profile=vehicle, disturbance_scale=disturbance_scale)
    flight.wall_s = wall_fly
    m = metrics(flight)
    m.update({
        "mission_form": form, "mission_items": len(items), "items_reached": reached,
        "two_process": {"sitl": sitl_stats, "autopilot": ap_stats, "exit_codes": codes},
        "total_wall_s": time.monotonic() - t_start,
    })
    (outdir / "metrics.json").write_text(json.dumps(m, indent=2))
    figures = write_figures([flight], str(outdir / "figures"),
                            f"{controller}, scenario {scenario}, s = {disturbance_scale:g}, "
                            f"over MAVLink")
    (outdir / "report.md").write_text(_report(m, figures, mission_path.name))
    say(f"fly: wrote {outdir / 'report.md'}")
    return m


def _wait_recording(path: Path, recorder: subprocess.Popen, timeout: float = 20.0) -> None:
    """Until the recorder has written the vehicle's status (its Zenoh links are up), so that
    the flight's first samples are not lost; RuntimeError if it never does."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if recorder.poll() is not None:
            raise RuntimeError(f"the telemetry recorder exited ({recorder.returncode})")
        try:
            if b"/v1/status" in path.read_bytes():
                return
        except FileNotFoundError:
            pass
        time.sleep(0.1)
    raise RuntimeError(f"the telemetry recorder heard nothing in {timeout:g} s")


def _fmt(v, unit="", digits=3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}g} {unit}".strip()
    return f"{v} {unit}".strip()


def _report(m: dict, figures: list[str], mission_name: str) -> str:
    two = m["two_process"]
    lines = [
        f"# Flight: {m['controller']} through scenario {m['scenario']} over MAVLink",
        "",
        f"Vehicle profile `{m['profile']}`, disturbance scale s = {m['disturbance_scale']:g}, "
        f"{m['duration_s']:.0f} s simulated, the helix as a `{m['mission_form']}` mission of "
        f"{m['mission_items']} items (`{mission_name}`), flown by separate SITL and autopilot "
        "processes in lockstep; parameters set with PARAM_SET, mission uploaded with the "
        "mission protocol, armed in AUTO.",
        "",
        "| metric | value |",
        "|---|---|",
        f"| RMS position error after 60 s | {_fmt(m['rms_error_after_60s_m'], 'm')} |",
        f"| max position error after 60 s | {_fmt(m['max_error_after_60s_m'], 'm')} |",
        f"| final position error | {_fmt(m['final_error_m'], 'm')} |",
        f"| settling time (2 m) | {_fmt(m['settling_time_2m_s'], 's')} |",
        f"| time at an actuator position limit | {100 * m['saturated_fraction']:.0f} % |",
        f"| peak thrust | {_fmt(m['peak_thrust_N'], 'N')} |",
        f"| loss of control | {m['lost_control_reason'] or 'none'} |",
        f"| mission items reached | {len(m['items_reached'])} "
        f"({', '.join(map(str, m['items_reached'][:12]))}"
        f"{' ...' if len(m['items_reached']) > 12 else ''}) |",
        f"| flight wall time | {_fmt(m['wall_s'], 's')} "
        f"({_fmt(m['realtime_factor'], 'x real time')}; the SITL's loop alone "
        f"{_fmt(two['sitl'].get('speedup'), 'x')}) |",
        f"| SITL start to arming (set-up) | {_fmt(two['sitl'].get('wait_armed_s'), 's')} |",
        f"| whole run, wall time | {_fmt(m['total_wall_s'], 's')} |",
        f"| autopilot control cycle p50 / p99 | "
        f"{_fmt(two['autopilot'].get('cycle_us_p50'), 'us')} / "
        f"{_fmt(two['autopilot'].get('cycle_us_p99'), 'us')} |",
        f"| SITL resends / stale / malformed | {two['sitl'].get('resends', '-')} / "
        f"{two['sitl'].get('stale', '-')} / {two['sitl'].get('link', {}).get('bad', '-')} |",
        "",
        "Files: `metrics.json`, `telemetry.jsonl` (Zenoh record, `airship record` format), "
        "`flight.tlog` (MAVLink as the ground station received it), `processes/*.log`.",
        "",
    ]
    lines += [f"![]({os.path.join('figures', f)})" for f in figures]
    return "\n".join(lines) + "\n"
