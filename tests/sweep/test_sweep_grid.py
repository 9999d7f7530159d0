"""The sweep's grid and folder: seed ranges, variants, and refusing another sweep's folder."""

from __future__ import annotations

import pytest

from spikeprof.errors import SpikeprofError
from spikeprof.sweep import grid


def test_seed_ranges_and_lists():
    assert grid.parse_seeds("0-4") == (0, 1, 2, 3, 4)
    assert grid.parse_seeds("3") == (3,)
    assert grid.parse_seeds("0,2, 7-8") == (0, 2, 7, 8)


@pytest.mark.parametrize("text", ["", "4-1", "a-b", "-1", "1-", "0,,1", "1.5", "0-2,2"])
def test_bad_seed_ranges_are_one_line_errors(text):
    with pytest.raises(SpikeprofError) as info:
        grid.parse_seeds(text)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("text", ["", "ann,", "ann,snn", "ann,ann"])
def test_bad_variant_lists_are_refused(text):
    with pytest.raises(SpikeprofError):
        grid.parse_variants(text)


def test_trials_run_seed_major_so_a_stopped_sweep_has_whole_seeds():
    spec = grid.make_spec("ssa,ttsa", "0-1", "highway", "cpu", 3)
    assert [t.name for t in spec.trials] == ["ssa-s0", "ttsa-s0", "ssa-s1", "ttsa-s1"]


def test_a_folder_of_another_sweep_is_refused_and_left_alone(tmp_path):
    spec = grid.make_spec("ann", "0-1", "highway", "cpu", 3, total_timesteps=100)
    assert grid.check_folder(tmp_path / "new", spec) is False
    grid.write_spec(tmp_path / "s", spec)
    before = (tmp_path / "s" / "sweep.json").read_bytes()
    assert grid.check_folder(tmp_path / "s", spec) is True
    assert grid.read_spec(tmp_path / "s") == spec
    for other, said in [(grid.make_spec("ann", "1", "highway", "cpu", 3, total_timesteps=100),
                         "may add seeds, not drop 0"),
                        (grid.make_spec("ssa", "0-1", "highway", "cpu", 3, total_timesteps=100),
                         "may add variants, not drop ann"),
                        (grid.make_spec("ann", "0-1", "highway", "cpu", 4, total_timesteps=100),
                         "(episodes 3, not 4)"),
                        (grid.make_spec("ann", "0-1", "highway", "cpu", 3, total_timesteps=200),
                         "dqn total_timesteps 100, not 200")]:
        with pytest.raises(SpikeprofError, match=said):
            grid.check_folder(tmp_path / "s", other)
    assert (tmp_path / "s" / "sweep.json").read_bytes() == before
    # More seeds and another variant: the same sweep, grown (its finished trials stay valid).
    assert grid.check_folder(tmp_path / "s", grid.make_spec("ann,ssa", "0-4", "highway", "cpu", 3,
                                                            total_timesteps=100)) is True
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(SpikeprofError, match="holds no sweep.json"):
        grid.check_folder(tmp_path / "other", spec)
