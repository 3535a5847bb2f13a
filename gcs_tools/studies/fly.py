"""``airship fly``: one flight of the paper's helix through SITL and autopilot processes.

1. start the autopilot and the SITL (lockstep) on free ports, each keeping its telemetry on
   board (``--telemetry-log``, :mod:`airship.io.samplelog`) besides publishing it over Zenoh;
2. over MAVLink, as a ground station would: set the controller's parameter set with
   PARAM_SET, upload the helix with the mission protocol, switch to AUTO and arm (the SITL
   holds the scenario's initial state until the vehicle arms, so t = 0 is the arming);
3. follow the flight (progress on simulated time, :mod:`gcs_tools.progress`), keeping a MAVLink
   ``.tlog`` of the link both ways on the simulation's clock (:class:`GroundClient`'s
   :class:`~gcs_tools.ground.client.Tlog`), with ATTITUDE asked for at :data:`ATTITUDE_HZ`;
4. stop the processes, put their two logs together in ``telemetry.jsonl`` (the format of
   ``airship record``) and from it write ``metrics.json`` (the fields of ``airship compare``),
   the figures and ``report.md``.

The record is the processes' onboard logs rather than a Zenoh subscriber's: it is complete
(a subscriber of the DROP topics loses samples when it falls behind) and costs the flight no
network traffic, which on two cores shared with a lockstep pair cost it up to a quarter of
its speed (BENCHMARKS.md).
"""

from __future__ import annotations

import json
import math
import os
import shutil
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
ATTITUDE_HZ = 12.5
"""The ATTITUDE rate asked for with MAV_CMD_SET_MESSAGE_INTERVAL, so that the log has at least
10 samples in every simulated second (the vehicle's default is SCHED_GCS_HZ, 4 Hz) with room for
the phase of its schedule. Not more: in lockstep every sample is work for both ends of a link
running at tens of times real time (at 20 Hz a 60 s flight took about three times as long as at
4 Hz on two busy cores). The vehicle paces streams on its own schedule; on the wall clock alone
a flight at 60 times real time would get one sample per 5 simulated seconds."""
FOLLOW_S = 0.02  # s of wall time between takes of the vehicle's datagrams in the flight


def holdable_scale(vehicle: str) -> float:
    """The largest disturbance scale of eq. (62) the vehicle holds on the helix at the
    guidance attitude (``airship authority``; the bracket's lower end at a 1e-3 tolerance,
    as in docs/results.md: 0.0127 for ``paper-dt``)."""
    from airship.analysis.authority import largest_scale
    from sitl.environment import PAPER_DISTURBANCE

    return round(largest_scale(V.get_profile(vehicle), PAPER_DISTURBANCE, tol=1e-3), 4)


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
    # The controller's set, less the vehicle's identity: setting SYSID_THISMAV to the ready
    # set's 1 would give this instance another system id at its next start.
    values = {k: v for k, v in table.load_set(controller).items() if k != "SYSID_THISMAV"}
    home = geo.Home(values["HOME_LAT"], values["HOME_LON"], values["HOME_ALT"])
    # One turn more than the flight: the mission then never brakes to its end point inside
    # the flight (braking from 20 m/s at MIS_ACC_LON takes 400 s and 4 km).
    items = missionfile.helix_mission(home, form=form, turns=math.ceil(duration / 300.0) + 1)
    mission_path = outdir / "helix.waypoints"
    missionfile.save_wpl(mission_path, items, home)

    logs = {name: outdir / "processes" / f"{name}.telemetry.jsonl"
            for name in ("autopilot", "sitl")}
    for path in logs.values():
        path.unlink(missing_ok=True)  # the logs are appended to
    sitl_args = ["--telemetry-log", str(logs["sitl"])]
    if speedup:
        sitl_args += ["--speedup", repr(speedup)]
    if seed is not None:
        sitl_args += ["--seed", str(seed)]
    rig = SitlRig(outdir / "processes", scenario=scenario, disturbance_scale=disturbance_scale,
                  vehicle=vehicle, duration=duration, telemetry=True, sitl_args=sitl_args,
                  autopilot_args=["--telemetry-log", str(logs["autopilot"])])
    record_path = outdir / "telemetry.jsonl"
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    try:
        rig.start_autopilot()
        rig.start_sitl()
        from gcs_tools.ground.client import GroundClient

        g = rig.ground = GroundClient(port=rig.listen_port)
        g.open_tlog(outdir / "flight.tlog")
        g.wait_heartbeat(60)
        wait_ready(g, 60)
        say(f"fly: vehicle up ({vehicle}, scenario {scenario}, s = {disturbance_scale:g})")
        _ask_attitude_rate(g, say)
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
        ack = g.arm()
        if ack.result != d.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"arming refused: {g.texts[-2:]}")
        say("fly: armed in AUTO")
        wall_fly = _follow(rig, g, duration, quiet)
        reached = list(g.reached)
    finally:
        codes = rig.stop()
        if rig.ground is not None:
            rig.ground.close_tlog()
    _join_logs(record_path, [logs["autopilot"], logs["sitl"]])
    sitl_stats = last_json(rig.log_text("sitl"))
    ap_stats = last_json(rig.log_text("autopilot"))
    for name, stats in (("autopilot", ap_stats), ("sitl", sitl_stats)):
        if err := stats.get("telemetry_log", {}).get("error"):
            print(f"fly: the {name}'s telemetry log stopped: {err}; the record ends there",
                  file=sys.stderr, flush=True)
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


def _ask_attitude_rate(g, say) -> None:
    """ATTITUDE at :data:`ATTITUDE_HZ` for the log; a vehicle that refuses or does not answer
    flies on at its own rate, and says so."""
    from gcs_tools.ground.client import Timeout

    try:
        result = g.message_rate(d.MAVLINK_MSG_ID_ATTITUDE, ATTITUDE_HZ).result
    except Timeout as exc:
        result = str(exc)
    if result != d.MAV_RESULT_ACCEPTED:
        say(f"fly: ATTITUDE at {ATTITUDE_HZ:g} Hz not taken ({result}); the log keeps the "
            "vehicle's rate")


def _follow(rig, g, duration: float, quiet: bool) -> float:
    """Until the SITL has flown ``duration`` and exited, telling the progress on simulated
    time; the wall time it took. RuntimeError after :data:`SITL_MAX_WALL`."""
    from gcs_tools.progress import Progress

    progress = None if quiet else Progress(
        "fly", duration, "s simulated", rate=lambda r: f"{r:.0f}x real time")
    t_fly = time.monotonic()
    try:
        while rig.sitl.poll() is None:
            g.drain(FOLLOW_S)
            if progress is not None:
                progress.update(min(g.sim_time, duration))
            if time.monotonic() - t_fly > SITL_MAX_WALL:
                raise RuntimeError("the flight did not end in time")
    finally:
        if progress is not None:
            progress.close()
    return time.monotonic() - t_fly


def _join_logs(out: Path, parts: list[Path]) -> None:
    """The processes' onboard logs one after the other in ``out`` (the readers group samples
    by topic, so their order across topics does not matter), the parts then removed."""
    with open(out, "wb") as f:
        for part in parts:
            if part.exists():
                with open(part, "rb") as src:
                    shutil.copyfileobj(src, f, 1 << 20)
                part.unlink()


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
        "Files: `metrics.json`, `telemetry.jsonl` (the two processes' onboard telemetry logs, "
        "`airship record` format), `flight.tlog` (MAVLink both ways, on the simulation's "
        "clock: `airship log`), `processes/*.log`.",
        "",
    ]
    lines += [f"![]({os.path.join('figures', f)})" for f in figures]
    return "\n".join(lines) + "\n"
