"""Property-based tests (hypothesis) of the seed-range parser and the safe JSON reader: whatever
the input, the answer is the right value or a one-line SpikeprofError, never another exception."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from spikeprof.errors import SpikeprofError  # noqa: E402
from spikeprof.files import read_json  # noqa: E402
from spikeprof.sweep.grid import MAX_TRIALS, parse_seeds  # noqa: E402

FAST = settings(max_examples=150, deadline=None)


@st.composite
def disjoint_ranges(draw):
    """Seed items ``a`` or ``a-b`` over disjoint, ascending spans, and the seeds they stand for."""
    items, seeds, start = [], [], draw(st.integers(0, 50))
    for _ in range(draw(st.integers(1, 6))):
        length = draw(st.integers(1, 40))
        end = start + length - 1
        items.append(str(start) if length == 1 and draw(st.booleans()) else f"{start}-{end}")
        seeds.extend(range(start, end + 1))
        start = end + 1 + draw(st.integers(0, 30))
    order = draw(st.permutations(range(len(items))))
    text = ",".join(draw(st.sampled_from(["", " "])) + items[i] for i in order)
    return text, [s for i in order for s in _expand(items[i])]


def _expand(item: str) -> list[int]:
    first, _, last = item.partition("-")
    return list(range(int(first), int(last or first) + 1))


@FAST
@given(disjoint_ranges())
def test_disjoint_ranges_parse_to_their_seeds_in_order(case):
    text, seeds = case
    assert parse_seeds(text) == tuple(seeds)


@FAST
@given(disjoint_ranges(), st.data())
def test_any_overlap_is_refused_as_repeated(case, data):
    text, seeds = case
    again = data.draw(st.sampled_from(seeds))
    with pytest.raises(SpikeprofError, match="repeated seed"):
        parse_seeds(f"{text},{again}")


@FAST
@given(st.text(alphabet="0123456789-, x\n", max_size=40))
def test_any_text_is_seeds_or_a_one_line_error(text):
    try:
        seeds = parse_seeds(text)
    except SpikeprofError as exc:
        assert "\n" not in str(exc)
    else:
        assert 0 < len(seeds) <= MAX_TRIALS and len(set(seeds)) == len(seeds)
        assert all(isinstance(s, int) and s >= 0 for s in seeds)


@FAST
@given(st.integers(0, 10**6), st.integers(0, 10**12))
def test_a_range_is_accepted_exactly_when_it_fits_the_maximum(first, length):
    text = f"{first}-{first + length}"
    if length + 1 <= MAX_TRIALS:
        assert len(parse_seeds(text)) == length + 1
    else:
        with pytest.raises(SpikeprofError, match="at most"):
            parse_seeds(text)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=10),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
    max_leaves=20)


@FAST
@given(json_values)
def test_read_json_reads_back_what_json_wrote(value):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "v.json"
        path.write_text(json.dumps(value), encoding="utf-8")
        assert read_json(path, "value") == value


@FAST
@given(st.binary(max_size=200) | st.builds(lambda n, c: c * n, st.integers(1, 300_000), st.sampled_from(
    ["[", "{\"a\":", "[{\"a\":"])))
def test_read_json_of_any_bytes_is_a_value_or_a_one_line_error_naming_the_file(data):
    data = data if isinstance(data, bytes) else data.encode()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "v.json"
        path.write_bytes(data)
        try:
            read_json(path, "value")
        except SpikeprofError as exc:
            assert "\n" not in str(exc) and str(path) in str(exc)
