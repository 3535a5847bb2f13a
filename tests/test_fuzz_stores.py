"""Property-based fuzzing of the crash-safe stores (autopilot/link/store.py).

A store file may be cut off, have bits flipped, be valid JSON of another layout, or even carry
a valid checksum over data of the wrong layout (built here with the store's own canonical
encoding and digest). Whatever it holds: ``load`` and ``load_last_good`` raise nothing but
StoreError, ``load_last_good`` gives the last good version or the defaults (never a damaged
value), and saving over a damaged store keeps the previous good version. Integers beyond the
float range, integer literals beyond Python's 4300 digits and nesting beyond the recursion
limit are left to the xfail tests at the end.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from airship.mission.items import MissionItem, check_mission
from autopilot.link import store
from autopilot.link.missions import MissionServer
from autopilot.link.store import StoreError
from fuzz_support import scratch
from params import table

NAMES = [p.name for p in table.TABLE]
SETTINGS = settings(max_examples=100, deadline=None, database=None)


def digest(data) -> str:
    """The store's canonical encoding and digest (checked equal to ``store._digest``)."""
    canon = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canon.encode()).hexdigest()


def forged(fmt, data, version=1, sha=None) -> bytes:
    """A store file as ``save`` writes it, with a valid checksum unless ``sha`` is given."""
    doc = {"format": fmt, "version": version, "sha256": digest(data) if sha is None else sha,
           "data": data}
    return (json.dumps(doc, sort_keys=True, indent=1) + "\n").encode()


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=8),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids,
                                                             max_size=4),
    max_leaves=12)
numbers = st.one_of(st.integers(-2**63, 2**63), st.floats(allow_nan=False,
                                                          allow_infinity=False),
                    st.floats(-100.0, 100.0))
params_data = st.dictionaries(st.one_of(st.sampled_from(NAMES), st.text(max_size=16)),
                              numbers, max_size=6)
floats_any = st.floats()  # NaN and infinities: the mission store writes them as text
items = st.builds(MissionItem, st.sampled_from([16, 18, 178, 22]), st.sampled_from([2, 5, 6, 1]),
                  floats_any, floats_any, floats_any, floats_any,
                  st.integers(-2**31, 2**31 - 1), st.integers(-2**31, 2**31 - 1), floats_any,
                  st.integers(0, 1))
good_items = st.builds(
    lambda x, y, z, p2: MissionItem(16, 6, 0.0, p2, 0.0, math.nan, x, y, z),
    st.integers(-900_000_000, 900_000_000), st.integers(-1_800_000_000, 1_800_000_000),
    st.floats(-1e4, 1e5), st.floats(0.0, 1e3))
mission_data = st.builds(store.mission_data, st.lists(st.one_of(good_items, items), max_size=5),
                         st.integers(-2, 6))


def data_of(fmt):
    # Not None for the others: load() gives None for "no file" too (see the xfail at the end).
    return {"params": params_data, "mission": mission_data}.get(
        fmt, json_values.filter(lambda v: v is not None))


@st.composite
def wrong_layout(draw, fmt):
    """Data of the wrong layout for ``fmt`` (each case wrong by construction)."""
    if fmt == "params":
        how = draw(st.sampled_from(["not dict", "bad value"]))
        if how == "not dict":
            return draw(json_values.filter(lambda v: not isinstance(v, dict)))
        bad = draw(st.one_of(st.none(), st.booleans(), st.text(max_size=5),
                             st.lists(st.integers(), max_size=2)))
        return {**draw(params_data), draw(st.sampled_from(NAMES)): bad}
    data = draw(mission_data)
    how = draw(st.sampled_from(["not dict", "fields", "items", "current", "row", "cell"]))
    if how == "not dict":
        return draw(json_values.filter(lambda v: not isinstance(v, dict)))
    if how == "fields":
        data["fields"] = draw(st.one_of(st.none(), st.lists(st.text(max_size=8), max_size=11),
                                        st.permutations(store.MISSION_FIELDS).filter(
                                            lambda f: f != store.MISSION_FIELDS)))
    elif how == "items":
        data["items"] = draw(st.one_of(st.none(), st.text(max_size=4), st.integers(),
                                       st.dictionaries(st.text(max_size=3), st.integers())))
    elif how == "current":
        data["current"] = draw(st.one_of(st.none(), st.booleans(), st.floats(),
                                         st.text(max_size=3)))
    elif how == "row":
        row = draw(st.one_of(st.none(), st.integers(), st.lists(st.integers(), max_size=20)
                             .filter(lambda r: len(r) != len(store.MISSION_FIELDS))))
        data["items"].insert(draw(st.integers(0, len(data["items"]))), row)
    else:
        row = list(store.mission_data([draw(good_items)], 0)["items"][0])
        k = draw(st.integers(0, len(row) - 1))
        name = store.MISSION_FIELDS[k]
        if name in ("param1", "param2", "param3", "param4", "z"):
            row[k] = draw(st.one_of(st.none(), st.booleans(), st.sampled_from(
                ["x", "NaN", "1.0", "Infinity", ""]), st.lists(st.floats(), max_size=1)))
        else:
            row[k] = draw(st.one_of(st.none(), st.booleans(), st.floats(0.5, 2.5),
                                    st.text(max_size=3)))
        data["items"].append(row)
    return data


def _not_json(name):
    raise ValueError(f"{name} is not strict JSON")


@st.composite
def damaged(draw, fmt, text: bytes) -> bytes:
    """The store file ``text`` (of format ``fmt``) damaged in one of the ways a disk, a crash or
    a hand edit damages a file."""
    try:  # a NaN or an infinity in it: damaged already (the store writes strict JSON)
        doc = json.loads(text, parse_constant=_not_json)
        ways = ["json", "format", "version", "no data", "sha", "nan", "layout", "utf16"] \
            if isinstance(doc, dict) and "data" in doc and "sha256" in doc else []
    except ValueError:  # damaged already
        ways = []
    ways += ["garbage", "empty"] + (["cut", "flip", "flips"] if text else [])
    how = draw(st.sampled_from(ways))
    if how == "cut":
        return text[:draw(st.integers(0, len(text) - 1))]
    if how in ("flip", "flips"):
        b = bytearray(text)
        for _ in range(1 if how == "flip" else draw(st.integers(2, 10))):
            b[draw(st.integers(0, len(b) - 1))] ^= 1 << draw(st.integers(0, 7))
        return bytes(b)
    if how == "garbage":
        return draw(st.binary(max_size=200))
    if how == "empty":
        return b""
    if how == "utf16":
        return json.dumps(doc, sort_keys=True, indent=1).encode("utf-16")  # the same, in UTF-16
    if how == "json":
        return json.dumps(draw(json_values)).encode()
    if how == "format":
        return forged(draw(st.text(max_size=8).filter(lambda f: f != fmt)), doc["data"])
    if how == "version":
        return forged(fmt, doc["data"], version=draw(st.sampled_from([0, 2, "1", None, 1.5,
                                                                      [1]])))
    if how == "no data":
        del doc["data"]
        return json.dumps(doc).encode()
    if how == "sha":
        return forged(fmt, doc["data"], sha=draw(st.one_of(
            st.text(max_size=64), st.just(doc["sha256"].upper()), st.just(digest([doc])))))
    if how == "nan":  # a NaN save() never writes, with the checksum of the data without it
        return json.dumps({**doc, "data": [doc["data"], math.nan]}).encode()
    if fmt in ("params", "mission"):  # "layout": a valid checksum over the wrong layout
        return forged(fmt, draw(wrong_layout(fmt)))
    return forged(fmt, draw(json_values), sha="0" * 64)


def outcome(path, fmt):
    """("ok", data) or ("refused", message): ``load`` raising anything else fails the test."""
    try:
        return "ok", store.load(path, fmt)
    except StoreError as exc:
        assert str(exc).startswith(str(path))
        return "refused", str(exc)


formats = st.sampled_from(["params", "mission", "test", "a format"])


# ---------------------------------------------------------------------------------------------
# Properties.


@SETTINGS
@given(formats.flatmap(lambda f: st.tuples(st.just(f), data_of(f))))
def test_save_then_load_gives_the_data(case):
    fmt, data = case
    assert store._digest(data) == digest(data)  # the forgeries below use the same digest
    with scratch() as tmp:
        path = Path(tmp) / "s.json"
        assert store.load(path, fmt) is None
        assert store.load_last_good(path, fmt) == (None, "")
        store.save(path, fmt, data)
        assert store.load(path, fmt) == data
        assert store.load_last_good(path, fmt) == (data, "")
        assert not store.previous(path).exists()


@settings(max_examples=250, deadline=None, database=None)
@given(st.data())
def test_a_damaged_store_falls_back_to_the_last_good_version(d):
    fmt = d.draw(formats)
    v1, v2, v3 = (d.draw(data_of(fmt)) for _ in range(3))
    with scratch() as tmp:
        path = Path(tmp) / "s.json"
        prev = store.previous(path)
        store.save(path, fmt, v1)
        store.save(path, fmt, v2)
        assert store.load(prev, fmt) == v1
        path.write_bytes(d.draw(damaged(fmt, path.read_bytes())))
        kind, got = outcome(path, fmt)
        harmless = kind == "ok"  # e.g. 1e5 written 1E5: the same data, the same digest
        if harmless:
            assert got == v2
        value, note = store.load_last_good(path, fmt)
        if harmless:
            assert (value, note) == (v2, "")
        else:
            assert value == v1 and "using the last good version s.json.prev" in note
            assert note.startswith(str(path))
        # The previous version damaged too: the defaults, and why.
        if d.draw(st.booleans()):
            prev.write_bytes(d.draw(damaged(fmt, prev.read_bytes())))
            kind_prev, _ = outcome(prev, fmt)
            value, note = store.load_last_good(path, fmt, empty="nothing")
            if kind_prev == "ok":
                assert value == (v2 if harmless else v1)
            elif harmless:
                assert (value, note) == (v2, "")
            else:
                assert value is None and note.endswith("; using nothing")
        good_prev = outcome(prev, fmt)
        # Saving over the damaged store keeps the previous good version.
        store.save(path, fmt, v3)
        assert store.load(path, fmt) == v3
        if harmless:
            assert store.load(prev, fmt) == v2
        else:
            assert outcome(prev, fmt) == good_prev
        assert sorted(p.name for p in Path(tmp).iterdir()) == ["s.json", "s.json.prev"]


@SETTINGS
@given(st.data())
def test_a_missing_store_with_a_previous_version_loads_it(d):
    """A crash between the two renames of save() leaves only the previous version."""
    fmt = d.draw(formats)
    v1, v2 = d.draw(data_of(fmt)), d.draw(data_of(fmt))
    with scratch() as tmp:
        path = Path(tmp) / "s.json"
        store.save(path, fmt, v1)
        store.save(path, fmt, v2)
        path.unlink()
        assert store.load_last_good(path, fmt) == (v1, "")


@SETTINGS
@given(st.lists(st.one_of(params_data, st.none()), min_size=1, max_size=3), st.data())
def test_param_store_keeps_only_values_the_table_accepts(versions, d):
    """ParamStore over any store history (damaged or not): every value it gives is one the
    table accepts; what it cannot use it names; what it saves it gives back."""
    start = table.load_set("do-bsmc2")
    with scratch() as tmp:
        path = Path(tmp) / "params.json"
        for v in versions:
            if v is None and path.exists():
                path.write_bytes(d.draw(damaged("params", path.read_bytes())))
            elif v is not None:
                store.save(path, "params", v)
        data, note = store.load_last_good(path, "params")
        ps = store.ParamStore(path, start)
        assert ps.note == note
        values = ps.values()
        assert set(values) == set(NAMES)
        for name, value in values.items():
            assert table.BY_NAME[name].check(value) == value
        unusable = 0
        for name, value in (data or {}).items():
            try:
                want = table.BY_NAME[name].check(value)
            except (KeyError, ValueError):
                unusable += 1
                assert name not in ps.saved
            else:
                assert ps.saved[name] == want
        assert len(ps.refused) == unusable and len(ps.saved) == len(data or {}) - unusable
        # Set over MAVLink (validated), saved, restarted: the same values.
        new = table.validated({**values, **{n: table.BY_NAME[n].lo for n in d.draw(
            st.lists(st.sampled_from(NAMES), max_size=3))}})
        ps.save(new)
        assert store.ParamStore(path, start).values() == new


@SETTINGS
@given(st.lists(st.one_of(mission_data, st.none()), min_size=1, max_size=3), st.data())
def test_the_mission_loaded_always_passes_check_mission(versions, d):
    """load_mission and a restarted MissionServer: the newest stored mission the vehicle
    takes, else an empty one, and never a mission check_mission refuses."""
    with scratch() as tmp:
        path = Path(tmp) / "mission.json"
        for v in versions:
            if v is None and path.exists():
                path.write_bytes(d.draw(damaged("mission", path.read_bytes())))
            elif v is not None:
                store.save(path, "mission", v)
        got, current, note = store.load_mission(path)
        assert check_mission(got) is None and 0 <= current < max(1, len(got))
        want = []
        for p in (path, store.previous(path)):
            kind, data = outcome(p, "mission")
            if kind == "ok" and data is not None:
                its, _ = store.mission_from_data(data)
                if check_mission(its) is None:
                    want = its
                    break
        assert store.mission_data(got, 0) == store.mission_data(want, 0)
        server = MissionServer(str(path))
        assert check_mission(server.items) is None
        kind, data = outcome(path, "mission")
        if kind == "ok" and data is not None and check_mission(
                store.mission_from_data(data)[0]) is None:
            assert store.mission_data(server.items, 0) == store.mission_data(got, 0)
        else:  # the server does not fall back to .prev: it starts empty
            assert server.items == []


# ---------------------------------------------------------------------------------------------
# Bugs found (xfail, strict).

DEEP = b'{"format": "params", "version": 1, "sha256": "", "data": ' + b"[" * 100_000
LONG_INT = b'{"format": "params", "version": 1, "sha256": "", "data": ' + b"1" * 5000 + b"}"


@pytest.mark.parametrize("text", [DEEP, LONG_INT], ids=["deep", "long int"])
@pytest.mark.parametrize("call", ["load", "load_last_good"])
def test_a_file_json_cannot_parse_is_a_store_error(tmp_path, text, call):
    path = tmp_path / "params.json"
    store.save(path, "params", {"VEL_K3": 2.0})
    store.save(path, "params", {"VEL_K3": 3.0})
    path.write_bytes(text)
    if call == "load":
        with pytest.raises(StoreError):
            store.load(path, "params")
    else:
        assert store.load_last_good(path, "params")[0] == {"VEL_K3": 2.0}


@pytest.mark.parametrize("text", [DEEP, LONG_INT], ids=["deep", "long int"])
def test_saving_over_a_file_json_cannot_parse_keeps_the_last_good(tmp_path, text):
    path = tmp_path / "params.json"
    store.save(path, "params", {"VEL_K3": 2.0})
    store.save(path, "params", {"VEL_K3": 3.0})
    path.write_bytes(text)
    store.save(path, "params", {"VEL_K3": 4.0})
    assert store.load(path, "params") == {"VEL_K3": 4.0}
    assert store.load(store.previous(path), "params") == {"VEL_K3": 2.0}


@pytest.mark.parametrize("call", ["load", "load_mission", "MissionServer"])
def test_a_mission_number_beyond_float_is_a_store_error(tmp_path, call):
    path = tmp_path / "mission.json"
    good = MissionItem(16, 6, 0.0, 5.0, 0.0, 0.0, 10, 10, 100.0)
    store.save(path, "mission", store.mission_data([good], 0))
    data = store.mission_data([good], 0)
    data["items"][0][2] = 10**400  # param1
    store.save(path, "mission", data)
    if call == "load":
        with pytest.raises(StoreError):
            store.load(path, "mission")
    elif call == "load_mission":
        items, _, note = store.load_mission(path)
        assert len(items) == 1 and "last good" in note
    else:
        assert MissionServer(str(path)).items == []


@pytest.mark.xfail(strict=True, reason=(
    "minor, only for formats without a layout: load() returns None both for a missing file and "
    "for a store whose data is JSON null, so load_last_good skips a valid null store and "
    "returns the older .prev (and save() drops a null store instead of keeping it as .prev)"))
def test_a_store_of_null_is_the_last_good_version(tmp_path):
    path = tmp_path / "s.json"
    store.save(path, "test", {"a": 1})
    store.save(path, "test", None)
    assert store.load_last_good(path, "test") == (None, "")


def test_a_stored_parameter_beyond_float_is_refused(tmp_path):
    path = tmp_path / "params.json"
    store.save(path, "params", {"VEL_K3": 10**400})
    ps = store.ParamStore(path, table.defaults())
    assert "VEL_K3" not in ps.saved and ps.refused
