"""The records synaptic ops leave for the fold are built by keyword, every field named."""

from __future__ import annotations

import pytest

from spikeprof.profiler import records
from spikeprof.profiler.records import ConvKey, MatmulKey, OpBytes, SynapticRecord

BUILDERS = [
    (MatmulKey, records.matmul_key),
    (ConvKey, records.conv_key),
    (OpBytes, records.op_bytes),
    (SynapticRecord, records.synaptic_record),
]


@pytest.mark.parametrize(("cls", "build"), BUILDERS, ids=lambda v: getattr(v, "__name__", ""))
def test_a_record_is_built_by_keyword_into_its_named_fields(cls, build):
    values = {name: f"value of {name}" for name in cls._fields}
    record = build(**values)
    assert type(record) is cls and record._asdict() == values
    assert record == cls(**values)


@pytest.mark.parametrize(("cls", "build"), BUILDERS, ids=lambda v: getattr(v, "__name__", ""))
def test_a_record_cannot_be_built_by_position_or_with_a_field_missing_or_unknown(cls, build):
    values = dict.fromkeys(cls._fields, 0)
    with pytest.raises(TypeError):
        build(*values.values())
    with pytest.raises(TypeError):
        build(**{name: 0 for name in cls._fields[1:]})
    with pytest.raises(TypeError):
        build(**values, extra=0)
