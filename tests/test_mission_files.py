"""Mission files (WPL 110, .plan) and mission -> trajectory conversion (SPEC section 9)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink.mission_files import (
    UNSET_XY,
    MissionFileError,
    PlanFile,
    format_plan,
    format_wpl,
    mission_from_waypoints,
    paper_5_2_mission,
    parse_plan,
    parse_wpl,
    read_plan,
    read_wpl,
    write_plan,
    write_wpl,
)
from usv_companion.mavlink.mission_items import MissionItem
from usv_companion.trajectory.from_mission import (
    MISSION_WIDE_SEQ,
    MissionRejected,
    mission_to_trajectory,
    validate_mission,
)
from usv_companion.trajectory.geodesy import geodetic_to_ned, ned_to_geodetic

REPO = Path(__file__).resolve().parents[1]
MISSIONS = REPO / "config" / "missions"

WP, SPEED = mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_DO_CHANGE_SPEED
LOCAL, GLOBAL_REL = mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
GROUND = float(mavlink.SPEED_TYPE_GROUNDSPEED)
ORIGIN = (47.3977419, 8.5455938)

MISSION_PLANNER_FILE = (
    "QGC WPL 110\n"
    "0\t1\t0\t16\t0\t0\t0\t0\t47.397741900\t8.545593800\t488.000000\t1\n"
    "1\t0\t3\t178\t1\t0.8\t-1\t0\t0\t0\t0\t1\n"
    "2\t0\t3\t16\t0\t0\t0\t0\t47.39800000\t8.54600000\t0.000000\t1\n"
)


def local_wp(seq: int, north: float, east: float, **kw: float) -> MissionItem:
    return MissionItem(seq=seq, frame=LOCAL, command=WP, x=round(north * 1e4),
                       y=round(east * 1e4), **kw)


def global_wp(seq: int, lat: float, lon: float, frame: int = GLOBAL_REL) -> MissionItem:
    return MissionItem(seq=seq, frame=frame, command=WP, x=round(lat * 1e7), y=round(lon * 1e7))


def change_speed(seq: int, speed: float, speed_type: float = GROUND) -> MissionItem:
    return MissionItem(seq=seq, frame=mavlink.MAV_FRAME_MISSION, command=SPEED,
                       param1=speed_type, param2=speed, param3=-1.0)


def renumber(items: list[MissionItem]) -> list[MissionItem]:
    return [it.with_seq(i) for i, it in enumerate(items)]


# --------------------------------------------------------------------------- round trips

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
int32 = st.integers(-(2**31), 2**31 - 1)
frames = st.sampled_from(
    [mavlink.MAV_FRAME_GLOBAL, LOCAL, mavlink.MAV_FRAME_MISSION, GLOBAL_REL,
     mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT]
)
items_strategy = st.lists(
    st.builds(
        MissionItem,
        seq=st.just(0),
        frame=frames,
        command=st.integers(0, 65535),
        current=st.integers(0, 1),
        autocontinue=st.integers(0, 1),
        param1=finite, param2=finite, param3=finite, param4=finite,
        x=int32, y=int32, z=finite,
    ),
    max_size=8,
).map(renumber)


@given(items_strategy)
def test_wpl_round_trip_is_identical(items: list[MissionItem]) -> None:
    assert parse_wpl(format_wpl(items)) == items


@given(items_strategy)
def test_plan_round_trip_is_identical(items: list[MissionItem]) -> None:
    # .plan has no 'current' field: items read back with current = 0.
    items = [replace(it, current=0) for it in items]
    home = (47.1, 8.2, 400.0)
    plan = parse_plan(format_plan(items, home))
    assert plan.items == items
    assert plan.planned_home == home


def test_file_round_trip_on_disk(tmp_path: Path) -> None:
    items = renumber([local_wp(0, 1.25, -3.5), change_speed(0, 0.75), local_wp(0, 10.0, 2.0)])
    write_wpl(tmp_path / "m.waypoints", items)
    write_plan(tmp_path / "m.plan", items)
    assert read_wpl(tmp_path / "m.waypoints") == items
    assert read_plan(tmp_path / "m.plan").items == items
    assert read_plan(tmp_path / "m.plan").planned_home is None


def test_plan_nan_params_are_json_null() -> None:
    item = MissionItem(seq=0, frame=GLOBAL_REL, command=WP, param4=math.nan, x=1, y=2)
    text = format_plan([item])
    assert json.loads(text)["mission"]["items"][0]["params"][3] is None
    assert math.isnan(parse_plan(text).items[0].param4)


def test_null_coordinates_read_as_unset_marker() -> None:
    item = MissionItem(seq=0, frame=mavlink.MAV_FRAME_MISSION, command=SPEED, x=UNSET_XY)
    text = format_plan([item])
    assert json.loads(text)["mission"]["items"][0]["params"][4] is None
    assert parse_plan(text).items == [item]
    assert parse_wpl("QGC WPL 110\n0\t0\t2\t178\t0\t0\t0\t0\tnan\t0\t0\t1\n")[0].x == UNSET_XY


def test_wpl_formats_coordinates_exactly() -> None:
    items = [global_wp(0, 47.3977419, -8.5455938), local_wp(1, -12.3456, 0.0001)]
    lines = format_wpl(items).splitlines()
    assert lines[0] == "QGC WPL 110"
    assert lines[1].split("\t")[8:10] == ["47.3977419", "-8.5455938"]
    assert lines[2].split("\t")[8:10] == ["-12.3456", "0.0001"]


def test_mission_planner_file_keeps_home_as_item_0() -> None:
    items = parse_wpl(MISSION_PLANNER_FILE)
    assert [it.seq for it in items] == [0, 1, 2]
    home = items[0]
    assert (home.frame, home.command, home.current) == (mavlink.MAV_FRAME_GLOBAL, WP, 1)
    assert (home.x, home.y, home.z) == (473977419, 85455938, 488.0)
    assert items[1].command == SPEED and items[1].param2 == 0.8
    assert (items[2].x, items[2].y) == (473980000, 85460000)


def test_wpl_accepts_space_separated_and_blank_lines() -> None:
    text = MISSION_PLANNER_FILE.replace("\t", "  ").replace("\n1 ", "\n\n1 ")
    assert parse_wpl(text) == parse_wpl(MISSION_PLANNER_FILE)


def test_plan_items_with_home_is_ardupilot_layout() -> None:
    plan = PlanFile([global_wp(0, 47.4, 8.5)], (47.3977419, 8.5455938, 488.0))
    items = plan.items_with_home()
    assert [it.seq for it in items] == [0, 1]
    assert (items[0].x, items[0].y, items[0].z) == (473977419, 85455938, 488.0)
    with pytest.raises(ValueError, match="plannedHomePosition"):
        PlanFile([]).items_with_home()


# --------------------------------------------------------------------------- malformed files

GOOD_LINE = "1\t0\t1\t16\t0\t0\t0\t0\t1.0\t2.0\t0\t1"
LINE_0, LINE_2 = "0" + GOOD_LINE[1:], "2" + GOOD_LINE[1:]


@pytest.mark.parametrize(
    ("text", "line", "match"),
    [
        ("", 1, "expected header"),
        ("QGC WPL 120\n", 1, "expected header"),
        ("QGC WPL 110\n0\t0\t1\t16\t0\t0\n", 2, "expected 12 tab-separated fields, got 6"),
        ("QGC WPL 110\n0\t0\tone\t16\t0\t0\t0\t0\t1\t2\t0\t1\n", 2, "frame must be an integer"),
        ("QGC WPL 110\n0\t0\t1\t16\tx\t0\t0\t0\t1\t2\t0\t1\n", 2, "param1 must be a number"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\tinf\t2\t0\t1\n", 2, "x .latitude.: .*not finite"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t999\t0\t1\n", 2, "y .longitude.: .*int32"),
        ("QGC WPL 110\n" + GOOD_LINE + "\n", 2, "index 1 out of sequence .expected 0."),
        (f"QGC WPL 110\n{LINE_0}\n\n\n{LINE_2}\n", 5, "index 2 out of sequence"),
    ],
)
def test_malformed_wpl_reports_line(text: str, line: int, match: str) -> None:
    with pytest.raises(MissionFileError, match=match) as info:
        parse_wpl(text, source="bad.waypoints")
    assert info.value.line == line
    assert str(info.value).startswith(f"bad.waypoints:{line}: ")
    assert isinstance(info.value, ValueError)


def _plan_text(items: list[dict]) -> str:
    doc = json.loads(format_plan([global_wp(0, 47.4, 8.5)]))
    doc["mission"]["items"] = items
    return json.dumps(doc, indent=4)


def _good_plan_item() -> dict:
    return json.loads(format_plan([global_wp(0, 47.4, 8.5)]))["mission"]["items"][0]


def test_malformed_plan_json_reports_line() -> None:
    text = format_plan([global_wp(0, 47.4, 8.5)]).replace('"command": 16,', '"command": 16')
    with pytest.raises(MissionFileError, match="invalid JSON") as info:
        parse_plan(text)
    assert info.value.line == next(
        i for i, ln in enumerate(text.splitlines(), start=1) if '"doJumpId"' in ln
    )


def test_complex_item_is_a_clear_error_with_its_line() -> None:
    complex_item = {"type": "ComplexItem", "complexItemType": "survey", "version": 5}
    text = _plan_text([_good_plan_item(), complex_item])
    with pytest.raises(MissionFileError, match=r"items\[1\]: ComplexItem \('survey'\)") as info:
        parse_plan(text)
    assert info.value.line is not None
    assert '"complexItemType"' in "\n".join(text.splitlines()[info.value.line - 1:][:3])


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"params": [0, 0, 0]}, "params must be a list of 7"),
        ({"params": [0, 0, 0, "a", 47.0, 8.0, 0]}, r"params\[3\] must be a number or null"),
        ({"command": 16.5}, "command must be an integer"),
        ({"autoContinue": 1}, "autoContinue must be true/false"),
        ({"type": "Weird"}, "unknown item type"),
        ({"params": [0, 0, 0, 0, 47.0, 1e300, 0]}, r"params\[4:6\].*int32"),
    ],
)
def test_malformed_plan_items(change: dict, match: str) -> None:
    text = _plan_text([_good_plan_item(), {**_good_plan_item(), **change}])
    with pytest.raises(MissionFileError, match=match) as info:
        parse_plan(text)
    lines = text.splitlines()
    assert info.value.line is not None and lines[info.value.line - 1].strip() == "{"
    # The item the error points at is the second one.
    assert sum(1 for ln in lines[: info.value.line] if ln.strip() == "{") >= 3


def test_plan_top_level_errors() -> None:
    with pytest.raises(MissionFileError, match="fileType"):
        parse_plan('{"fileType": "Mission"}')
    with pytest.raises(MissionFileError, match="mission.items"):
        parse_plan('{"fileType": "Plan", "mission": {}}')
    doc = json.loads(format_plan([]))
    doc["mission"]["plannedHomePosition"] = [1, 2]
    with pytest.raises(MissionFileError, match="plannedHomePosition"):
        parse_plan(json.dumps(doc))


# --------------------------------------------------------------------------- shipped files


def test_shipped_paper_files_match_the_generator() -> None:
    shipped = read_wpl(MISSIONS / "paper-5.2.waypoints")
    regenerated = paper_5_2_mission()
    assert len(shipped) == len(regenerated)
    for a, b in zip(shipped, regenerated, strict=True):
        assert (a.seq, a.frame, a.command, a.x, a.y) == (b.seq, b.frame, b.command, b.x, b.y)
        assert a.param2 == pytest.approx(b.param2, rel=1e-12)
    assert read_plan(MISSIONS / "paper-5.2.plan").items == shipped


def test_shipped_paper_file_layout() -> None:
    items = read_wpl(MISSIONS / "paper-5.2.waypoints")
    nav = [it for it in items if it.command == WP]
    assert len(nav) == 101 and all(it.frame == LOCAL for it in nav)
    assert (nav[0].x, nav[0].y) == (0, 15000)  # (0, 1.5) m: x_d(0) = 0, y_d(0) = 1.5
    assert items[0].command == WP and items[1].command == SPEED
    speeds = [it for it in items if it.command == SPEED]
    assert all(it.param1 == GROUND and 0.4 < it.param2 < 0.9 for it in speeds)
    # Every waypoint after the first is preceded by the speed of the leg into it.
    mission = mission_to_trajectory(items)
    np.testing.assert_allclose(sorted(mission.seq_times.values()), np.arange(0.0, 201.0, 2.0),
                               atol=1e-9)


def test_generated_global_mission_keeps_leg_times() -> None:
    wp = np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 40.0]])
    items = mission_from_waypoints(wp, [0.5, 0.8], origin=ORIGIN)
    nav = [it for it in items if it.command == WP]
    assert all(it.frame == GLOBAL_REL for it in nav)
    mission = mission_to_trajectory(items, origin=ORIGIN)
    assert list(mission.seq_times.values()) == pytest.approx([0.0, 60.0, 110.0], abs=1e-9)
    np.testing.assert_allclose(mission.trajectory.points, wp, atol=0.01)


# --------------------------------------------------------------------------- mission -> path


def test_local_mission_speeds_apply_to_following_legs() -> None:
    items = renumber([
        local_wp(0, 0.0, 0.0),
        change_speed(0, 0.5),
        local_wp(0, 10.0, 0.0),        # leg 0 -> 1 at 0.5: 20 s
        change_speed(0, -1.0),         # no change
        local_wp(0, 10.0, 10.0),       # 0.5: 20 s
        change_speed(0, 0.0),          # 0 = no change
        change_speed(0, 3.0, 2.0),     # climb speed: ignored
        local_wp(0, 20.0, 10.0),       # 0.5: 20 s
        change_speed(0, -2.0),         # back to default (0.25)
        local_wp(0, 20.0, 20.0),       # 40 s
    ])
    mission = mission_to_trajectory(items, default_speed=0.25)
    assert mission.seq_times == pytest.approx({0: 0.0, 2: 20.0, 4: 40.0, 7: 60.0, 9: 100.0})
    np.testing.assert_allclose(mission.trajectory.leg_speeds, [0.5, 0.5, 0.5, 0.25])
    assert mission.sample(40.0)[:2] == pytest.approx((10.0, 10.0))
    assert mission.duration == pytest.approx(100.0)


def test_default_speed_until_first_change() -> None:
    items = renumber([local_wp(0, 0.0, 0.0), local_wp(0, 3.0, 4.0)])
    assert mission_to_trajectory(items, default_speed=0.5).duration == pytest.approx(10.0)


def test_global_mission_converts_with_the_origin() -> None:
    lat, lon = ned_to_geodetic(100.0, -50.0, ORIGIN)
    items = renumber([global_wp(0, *ORIGIN), global_wp(0, lat, lon, mavlink.MAV_FRAME_GLOBAL_INT)])
    mission = mission_to_trajectory(items, origin=ORIGIN, default_speed=1.0)
    end = mission.trajectory.points[-1]
    assert tuple(end) == pytest.approx((100.0, -50.0), abs=0.02)  # degE7 ~ 1 cm
    assert tuple(end) == pytest.approx(
        geodetic_to_ned(round(lat * 1e7) / 1e7, round(lon * 1e7) / 1e7, ORIGIN), abs=1e-9
    )


def test_start_far_away_prepends_a_lead_in_leg() -> None:
    items = renumber([change_speed(0, 0.8), local_wp(0, 10.0, 0.0), change_speed(0, 0.5),
                      local_wp(0, 20.0, 0.0)])
    mission = mission_to_trajectory(items, start_xy=(-30.0, 0.0), far_threshold_m=5.0)
    assert mission.lead_in
    assert mission.sample(0.0)[:2] == pytest.approx((-30.0, 0.0))
    # The lead-in leg runs at the speed in effect at the first waypoint (0.8 m/s).
    assert mission.seq_times == pytest.approx({1: 40.0 / 0.8, 3: 40.0 / 0.8 + 20.0})
    assert mission.sample(mission.seq_times[1])[:2] == pytest.approx((10.0, 0.0))


def test_start_near_the_first_waypoint_starts_there() -> None:
    items = renumber([local_wp(0, 10.0, 0.0), local_wp(0, 20.0, 0.0)])
    mission = mission_to_trajectory(items, start_xy=(7.0, 0.0), far_threshold_m=5.0)
    assert not mission.lead_in
    assert mission.sample(0.0)[:2] == pytest.approx((10.0, 0.0))
    assert mission.seq_times[0] == 0.0


def test_single_waypoint_is_a_go_to_when_start_is_far() -> None:
    items = [local_wp(0, 10.0, 0.0)]
    mission = mission_to_trajectory(items, start_xy=(0.0, 0.0), default_speed=1.0)
    assert mission.lead_in and mission.seq_times == {0: pytest.approx(10.0)}
    rejected = validate_mission(items, start_xy=(8.0, 0.0))
    assert rejected is not None and rejected.result == mavlink.MAV_MISSION_INVALID


def test_skip_home_ignores_item_0() -> None:
    items = parse_wpl(MISSION_PLANNER_FILE)
    with_home = mission_to_trajectory(items, origin=ORIGIN)
    assert set(with_home.seq_times) == {0, 2}
    # Without home, a single waypoint is left: it needs the vehicle far away to make a path.
    rejected = validate_mission(items, origin=ORIGIN, skip_home=True)
    assert rejected is not None and rejected.result == mavlink.MAV_MISSION_INVALID
    start = geodetic_to_ned(*ORIGIN, ORIGIN)
    mission = mission_to_trajectory(items, origin=ORIGIN, start_xy=start, skip_home=True,
                                    far_threshold_m=1.0)
    assert set(mission.seq_times) == {2} and mission.lead_in
    assert mission.trajectory.leg_speeds[0] == pytest.approx(0.8)


def test_reached_between_and_current_seq() -> None:
    items = renumber([local_wp(0, 0.0, 0.0), change_speed(0, 1.0), local_wp(0, 10.0, 0.0),
                      local_wp(0, 20.0, 0.0)])
    mission = mission_to_trajectory(items)
    assert mission.reached_between(-1.0, 0.0) == [0]
    assert mission.reached_between(0.0, 9.99) == []
    assert mission.reached_between(9.99, 20.0) == [2, 3]
    assert [mission.current_seq(t) for t in (0.0, 5.0, 10.0, 15.0, 25.0)] == [2, 2, 3, 3, 3]


REJECTIONS = [
    # (items, kwargs, result, seq)
    ([local_wp(0, 0, 0), MissionItem(seq=1, frame=LOCAL, command=mavlink.MAV_CMD_NAV_LOITER_UNLIM)],
     {}, mavlink.MAV_MISSION_UNSUPPORTED, 1),
    ([MissionItem(seq=0, frame=mavlink.MAV_FRAME_BODY_FRD, command=WP), local_wp(1, 5, 0)],
     {}, mavlink.MAV_MISSION_UNSUPPORTED_FRAME, 0),
    ([local_wp(0, 0, 0), global_wp(1, 47.4, 8.5)], {}, mavlink.MAV_MISSION_UNSUPPORTED_FRAME, 1),
    ([global_wp(0, *ORIGIN), global_wp(1, 91.0, 8.5)], {"origin": ORIGIN},
     mavlink.MAV_MISSION_INVALID_PARAM5_X, 1),
    ([global_wp(0, *ORIGIN), global_wp(1, 47.4, -181.0)], {"origin": ORIGIN},
     mavlink.MAV_MISSION_INVALID_PARAM6_Y, 1),
    ([global_wp(0, *ORIGIN), MissionItem(seq=1, frame=GLOBAL_REL, command=WP, x=math.nan)],
     {"origin": ORIGIN}, mavlink.MAV_MISSION_INVALID_PARAM5_X, 1),
    ([global_wp(0, *ORIGIN), MissionItem(seq=1, frame=GLOBAL_REL, command=WP, x=473977419,
                                         y=math.inf)],
     {"origin": ORIGIN}, mavlink.MAV_MISSION_INVALID_PARAM6_Y, 1),
    ([global_wp(0, *ORIGIN), global_wp(1, 0.0, 0.0)], {"origin": ORIGIN},  # "unset" 0/0
     mavlink.MAV_MISSION_INVALID_PARAM5_X, 1),
    ([local_wp(0, 0, 0), local_wp(1, 0, 20_000)], {}, mavlink.MAV_MISSION_INVALID_PARAM6_Y, 1),
    ([local_wp(0, 0, 0), change_speed(1, -3.0), local_wp(2, 5, 0)], {},
     mavlink.MAV_MISSION_INVALID_PARAM2, 1),
    ([local_wp(0, 0, 0), change_speed(1, math.nan), local_wp(2, 5, 0)], {},
     mavlink.MAV_MISSION_INVALID_PARAM2, 1),
    ([local_wp(0, 0, 0), change_speed(1, 2.5), local_wp(2, 5, 0)], {"max_speed": 1.0},
     mavlink.MAV_MISSION_INVALID_PARAM2, 1),
    ([local_wp(0, 0, 0), change_speed(1, 0.5, 9.0), local_wp(2, 5, 0)], {},
     mavlink.MAV_MISSION_INVALID_PARAM1, 1),
    ([local_wp(0, 0, 0), local_wp(1, 5, 0, param1=5.0)], {}, mavlink.MAV_MISSION_INVALID_PARAM1, 1),
    ([local_wp(0, 3, 4)], {}, mavlink.MAV_MISSION_INVALID, MISSION_WIDE_SEQ),
    ([local_wp(0, 3, 4), local_wp(1, 3, 4)], {}, mavlink.MAV_MISSION_INVALID, MISSION_WIDE_SEQ),
    ([change_speed(0, 1.0)], {}, mavlink.MAV_MISSION_INVALID, MISSION_WIDE_SEQ),
    ([], {}, mavlink.MAV_MISSION_INVALID, MISSION_WIDE_SEQ),
]


@pytest.mark.parametrize(("items", "kwargs", "result", "seq"), REJECTIONS)
def test_rejections_carry_the_mission_result(
    items: list[MissionItem], kwargs: dict, result: int, seq: int
) -> None:
    with pytest.raises(MissionRejected) as info:
        mission_to_trajectory(items, **kwargs)
    assert (info.value.result, info.value.seq) == (result, seq)
    assert info.value.message and info.value.result_name in str(info.value)
    assert validate_mission(items, **kwargs) == info.value


def test_every_rejection_code_is_covered() -> None:
    codes = {r[2] for r in REJECTIONS}
    assert codes >= {
        mavlink.MAV_MISSION_UNSUPPORTED, mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
        mavlink.MAV_MISSION_INVALID_PARAM5_X, mavlink.MAV_MISSION_INVALID_PARAM6_Y,
        mavlink.MAV_MISSION_INVALID_PARAM2, mavlink.MAV_MISSION_INVALID,
    }


def test_validate_mission_accepts_a_good_mission() -> None:
    assert validate_mission(paper_5_2_mission()) is None


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"default_speed": 0.0}, "default_speed"),
        ({"far_threshold_m": -1.0}, "far_threshold_m"),
        ({"max_speed": 0.1}, "default_speed .* above max_speed"),
        ({"start_xy": (math.nan, 0.0)}, "start_xy"),
    ],
)
def test_bad_arguments_are_value_errors(kwargs: dict, match: str) -> None:
    items = renumber([local_wp(0, 0.0, 0.0), local_wp(0, 10.0, 0.0)])
    with pytest.raises(ValueError, match=match):
        mission_to_trajectory(items, **kwargs)
