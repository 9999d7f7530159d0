"""Energy model: tables, layerwise estimate from profiler counts, the paper's appendix formula."""

from __future__ import annotations

import json

import pytest
import snntorch as snn
import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import energy, profile


def test_horowitz_tables_hold_the_45nm_figures():
    fp32, fp16, int8 = energy.get_table("fp32"), energy.get_table("fp16"), energy.get_table("int8")
    assert (fp32.e_mac, fp32.e_ac, fp32.e_mult) == (4.6, 0.9, 3.7)
    assert (fp16.e_mac, fp16.e_ac, fp16.e_mult) == (1.5, 0.4, 1.1)
    assert (int8.e_mac, int8.e_ac, int8.e_mult) == (0.23, 0.03, 0.2)
    assert energy.resolve_table() == fp32  # the default


def test_paper_estimate_equals_the_appendix_formula():
    # Appendix: E_SNN per op = T x density x E_AC = 5 x 0.17 x 0.9 = 0.765 pJ (the paper's "0.77").
    fp32 = energy.get_table("fp32")
    assert energy.paper_energy(1.0, fp32, spiking=True, num_steps=5, density=0.17) == pytest.approx(0.765)
    snn_pj = energy.paper_energy(2_000_000, fp32, spiking=True, num_steps=5, density=0.17)
    assert snn_pj == pytest.approx(1_530_000)
    assert energy.paper_energy(2_000_000, fp32, spiking=False) == pytest.approx(9_200_000)
    with pytest.raises(SpikeprofError, match="density must be in"):
        energy.paper_energy(1.0, fp32, spiking=True, num_steps=5, density=1.5)


class Tiny(nn.Module):
    def __init__(self):
        super().__init__()
        self.fc1 = nn.Linear(3, 4)
        self.norm = nn.LayerNorm(4)
        self.lif = snn.Leaky(beta=0.5, init_hidden=True)
        self.fc2 = nn.Linear(4, 2)

    def forward(self, x):
        return self.fc2(self.lif(self.norm(self.fc1(x)) * 3))


@pytest.mark.parametrize("table_name", ["fp32", "int8"])
def test_layerwise_energy_is_counts_times_table_values(table_name):
    torch.manual_seed(0)
    model = Tiny()
    with torch.no_grad(), profile(model) as prof:
        model(torch.rand(2, 3) + 0.1)
    result = prof.result()
    table = energy.get_table(table_name)
    assert result.total("macs") > 0 and result.total("acs") > 0 and result.total("other_ops") > 0
    for layer in result.layers:
        e = energy.layerwise_energy(layer.macs, layer.acs, layer.other_adds, layer.other_mults, table)
        assert e.mac_pj == pytest.approx(layer.macs * table.e_mac)
        assert e.ac_pj == pytest.approx(layer.acs * table.e_ac)
        assert e.other_pj == pytest.approx(layer.other_adds * table.e_add + layer.other_mults * table.e_mult)
        assert e.total_pj == pytest.approx(e.mac_pj + e.ac_pj + e.other_pj)
    fc2 = result.layer("fc2")  # spike input: ACs only
    fc2_pj = energy.layerwise_energy(fc2.macs, fc2.acs, 0, 0, table).total_pj
    assert fc2_pj == pytest.approx(fc2.acs * table.e_ac)


def test_custom_table_defaults_add_and_mult_from_mac_and_ac():
    table = energy.EnergyTable.custom(e_mac=2.0, e_ac=0.5)
    assert (table.e_add, table.e_mult) == (0.5, 1.5)
    assert energy.resolve_table(e_mac=2.0, e_ac=0.5) == table


def test_json_table_is_loaded_and_bad_files_give_one_line_errors(tmp_path):
    good = tmp_path / "chip.json"
    good.write_text(json.dumps({"e_mac": 3.0, "e_ac": 1.0, "e_mult": 2.5}))
    table = energy.resolve_table(str(good))
    assert (table.name, table.e_mac, table.e_ac, table.e_add, table.e_mult) == ("chip", 3.0, 1.0, 1.0, 2.5)

    cases = {
        "broken.json": ("{not json", "not valid JSON"),
        "list.json": ("[1, 2]", "must be a JSON object"),
        "extra.json": ('{"e_mac": 1, "e_ac": 0.1, "e_mem": 5}', "unknown keys e_mem"),
        "missing.json": ('{"e_mac": 1}', "lacks e_ac"),
        "negative.json": ('{"e_mac": -1, "e_ac": 0.1}', "must be a positive pJ number"),
        "text.json": ('{"e_mac": "4.6", "e_ac": 0.9}', "must be a positive pJ number"),
    }
    for name, (text, message) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(SpikeprofError, match=message) as info:
            energy.resolve_table(str(path))
        assert "\n" not in str(info.value)
    with pytest.raises(SpikeprofError, match="cannot read"):
        energy.resolve_table(str(tmp_path / "absent.json"))


def test_bad_table_choices_name_the_valid_ones():
    with pytest.raises(SpikeprofError, match="valid choices: fp32, fp16, int32, int8"):
        energy.resolve_table("fp64")
    with pytest.raises(SpikeprofError, match="both --e-mac and --e-ac"):
        energy.resolve_table(e_mac=4.6)
    with pytest.raises(SpikeprofError, match="not both"):
        energy.resolve_table("fp16", e_mac=4.6, e_ac=0.9)


def test_energy_per_episode_scales_by_mean_episode_length():
    assert energy.per_episode(10.0, decisions=300, episodes=20) == pytest.approx(150.0)
