"""SystemParams <-> JSON, dotted overrides (enums included), unknown keys refused by name."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from mec.config_io import from_jsonable, parse_override, to_jsonable, with_overrides, write_json_atomic
from mec.params import Beamformer, ChannelParams, CollisionCombine, PenaltyShape, SystemParams, TaskParams


def _non_default() -> SystemParams:
    p = SystemParams()
    return dataclasses.replace(
        p,
        channel=dataclasses.replace(p.channel, beamformer=Beamformer.MRC, csi_error_rel=0.1, antennas_x=3),
        tasks=dataclasses.replace(p.tasks, deadline_s=0.75, num_types=3),
        reward=dataclasses.replace(
            p.reward, penalty_shape=PenaltyShape.CEILING, collision_combine=CollisionCombine.MEAN
        ),
        flight=dataclasses.replace(p.flight, separation_min_m=25.0),
    )


@pytest.mark.parametrize("params", [SystemParams(), _non_default()])
def test_round_trip_through_json_text(params: SystemParams) -> None:
    text = json.dumps(to_jsonable(params))
    back = from_jsonable(SystemParams, json.loads(text))
    assert back == params
    assert isinstance(back.channel.beamformer, Beamformer)


def test_json_holds_plain_values() -> None:
    data = to_jsonable(_non_default())
    assert data["channel"]["beamformer"] == "mrc"
    assert data["reward"]["penalty_shape"] == "ceiling"
    assert data["tasks"]["deadline_s"] == 0.75
    assert to_jsonable(SystemParams())["tasks"]["deadline_s"] is None


def test_missing_keys_take_defaults() -> None:
    back = from_jsonable(SystemParams, {"channel": {"csi_error_rel": 0.2}})
    assert back.channel.csi_error_rel == 0.2
    assert back.channel.bandwidth_hz == ChannelParams().bandwidth_hz
    assert back.tasks == TaskParams()


def test_dotted_overrides_with_enums_and_numbers() -> None:
    p = with_overrides(
        SystemParams(),
        {
            "channel.csi_error_rel": "0.1",
            "channel.beamformer": "mrc",
            "reward.penalty_shape": "CEILING",
            "scenario.num_ues": "30",
            "tasks.deadline_s": "0.5",
            "flight.separation_min_m": "40",
        },
    )
    assert p.channel.csi_error_rel == 0.1
    assert p.channel.beamformer is Beamformer.MRC
    assert p.reward.penalty_shape is PenaltyShape.CEILING
    assert p.num_ues == 30 and isinstance(p.num_ues, int)
    assert p.deadline_s == 0.5
    assert p.flight.separation_min_m == 40.0
    # The original is untouched: overrides build a copy.
    assert SystemParams().channel.beamformer is Beamformer.MMSE


def test_override_back_to_none() -> None:
    p = with_overrides(SystemParams(tasks=TaskParams(deadline_s=0.5)), {"tasks.deadline_s": "none"})
    assert p.tasks.deadline_s is None and p.deadline_s == 1.0


def test_unknown_override_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="bandwith_hz"):
        with_overrides(SystemParams(), {"channel.bandwith_hz": "1e6"})
    with pytest.raises(ValueError, match="chanel"):
        with_overrides(SystemParams(), {"chanel.bandwidth_hz": "1e6"})
    with pytest.raises(ValueError, match="has no fields"):
        with_overrides(SystemParams(), {"channel.bandwidth_hz.x": "1"})


def test_unknown_json_key_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="bandwith_hz"):
        from_jsonable(SystemParams, {"channel": {"bandwith_hz": 1e6}})
    with pytest.raises(ValueError, match="extra"):
        from_jsonable(SystemParams, {"extra": 1})


def test_bad_values_are_refused() -> None:
    with pytest.raises(ValueError, match="beamformer"):
        with_overrides(SystemParams(), {"channel.beamformer": "zf"})
    with pytest.raises(ValueError, match="num_ues"):
        with_overrides(SystemParams(), {"scenario.num_ues": "2.5"})
    with pytest.raises(ValueError, match="csi_error_rel"):
        with_overrides(SystemParams(), {"channel.csi_error_rel": "1.5"})
    with pytest.raises(ValueError, match="bandwidth_hz"):
        from_jsonable(SystemParams, {"channel": {"bandwidth_hz": "wide"}})
    with pytest.raises(ValueError, match="num_ues"):
        from_jsonable(SystemParams, {"scenario": {"num_ues": True}})


def test_parse_override() -> None:
    assert parse_override("channel.csi_error_rel = 0.1") == ("channel.csi_error_rel", "0.1")
    assert parse_override("a.b=c=d") == ("a.b", "c=d")
    with pytest.raises(ValueError, match=r"FIELD\.PATH=VALUE"):
        parse_override("channel.csi_error_rel")


def test_write_json_atomic_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "config.json"
    write_json_atomic(path, to_jsonable(_non_default()))
    assert from_jsonable(SystemParams, json.loads(path.read_text())) == _non_default()
    write_json_atomic(path, to_jsonable(SystemParams()))
    assert from_jsonable(SystemParams, json.loads(path.read_text())) == SystemParams()
