"""The C spike test and non-zero counts (``profiler.nonzero``) against the PyTorch path they replace."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from spikeprof.profiler import nonzero, profile, synaptic

pytestmark = pytest.mark.skipif(nonzero._kernel() is None, reason="no C compiler: the kernel cannot be built")


def _torch_terms(x: torch.Tensor, dims):
    """(is a spike tensor, non-zeros summed over dims) the PyTorch way (``synaptic``'s fold)."""
    a = x.abs()
    nz = a.sign()
    bad = torch.addcmul(a, nz, a.amax(), value=-1).sum().double()
    sums = nz.sum(dim=dims, dtype=torch.float64) if dims is not None else nz.sum(dtype=torch.float64)
    return bool(bad == 0), sums


def _values(kind: str, shape, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    mask = torch.rand(shape, generator=gen) < 0.3
    signs = torch.where(torch.rand(shape, generator=gen) < 0.5, -1.0, 1.0)
    if kind == "binary":
        return mask.float()
    if kind == "ternary":
        return mask * signs
    if kind == "scaled":  # {0, +-0.18}: snnTorch's graded spikes, one magnitude
        return mask * signs * 0.18
    if kind == "almost":  # one value 1 ulp below the others: not a spike tensor
        x = mask * 0.3
        x.view(-1)[int(mask.view(-1).nonzero()[0])] = torch.nextafter(torch.tensor(0.3), torch.tensor(0.0))
        return x
    if kind == "negative-zero":  # -0.0 is a zero
        return torch.where(mask, 1.0, -0.0)
    if kind == "subnormal":  # subnormal spikes: one (tiny) magnitude
        return mask * 1e-40
    if kind == "real":
        return torch.randn(shape, generator=gen) * mask
    if kind == "zeros":
        return torch.zeros(shape)
    raise ValueError(kind)


KINDS = ["binary", "ternary", "scaled", "almost", "negative-zero", "subnormal", "real", "zeros"]
# (shape, dims): a whole operand; a convolution input's per-position counts; the two operands of a
# product of possible spike tensors (per inner index).
LAYOUTS = [
    ((7, 300), None), ((3, 4, 9, 11), (0, 1)), ((5, 6, 13), (1,)), ((5, 13, 6), (2,)), ((2, 3, 4), (0, 1, 2)),
]


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda c: f"{c[0]}-{c[1]}")
@pytest.mark.parametrize("kind", KINDS)
def test_native_counts_equal_the_torch_path(kind, layout):
    shape, dims = layout
    x = _values(kind, shape)
    counted = nonzero.count(x, dims)
    assert counted is not None
    spike, sums = _torch_terms(x, dims)
    assert (counted[0].item() == 0) == spike
    assert spike == (kind not in ("almost", "real"))
    assert torch.equal(counted[1:].reshape(sums.shape), sums)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_a_nan_or_an_infinity_is_left_to_the_torch_path(bad):
    x = _values("binary", (4, 100))
    x[2, 7] = bad
    assert nonzero.count(x, None) is None


def test_other_dtypes_strides_and_sizes_are_left_to_the_torch_path():
    x = _values("binary", (8, 50))
    assert nonzero.count(x.double(), None) is None
    assert nonzero.count(x.bool(), None) is None
    assert nonzero.count(x.t(), None) is None  # not contiguous
    assert nonzero.count(torch.zeros(0), None) is None
    assert nonzero.count(x.view(2, 4, 50), (0, 2)) is None  # not a contiguous range of dims
    assert nonzero.count(x, None) is not None


class SpikingMix(nn.Module):
    """A convolution and a linear layer on spikes, a product of two spike tensors, one of a spike and
    a real tensor, and real inputs: every operand form the synaptic records take."""

    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(2, 3, 3, stride=2, padding=1)
        self.fc = nn.Linear(48, 16)

    def forward(self, x):
        s = (self.conv(x) > 0).float()
        h = self.fc(s.flatten(1))
        q = (h > 0).float().view(-1, 4, 4)
        k = (h < 0.1).float().view(-1, 4, 4)
        mixed = torch.bmm(torch.bmm(q, k.transpose(1, 2)), h.view(-1, 4, 4))
        return mixed.flatten(1) + self.fc(torch.randn(1, 48))


def test_profiles_with_and_without_the_kernel_are_equal(monkeypatch):
    torch.manual_seed(0)
    model = SpikingMix().eval()
    x = (torch.rand(3, 2, 8, 8) < 0.4).float()
    results = []
    for native in (True, False):
        if not native:
            monkeypatch.setattr(nonzero, "count_flagged", lambda x, dims, integers=False: None)
        forms = []
        side = synaptic._side

        def spy(*args, _side=side, _forms=forms, **kwargs):
            out = _side(*args, **kwargs)
            _forms.append(out[2])
            return out

        monkeypatch.setattr(synaptic, "_side", spy)
        torch.manual_seed(1)
        with torch.no_grad(), profile(model) as prof:
            for _ in range(3):
                model(x)
        results.append(prof.result())
        monkeypatch.setattr(synaptic, "_side", side)
        assert ("native" in forms) == native
    with_kernel, without = results
    assert with_kernel.layers == without.layers
    assert with_kernel.layer("fc").acs > 0 and with_kernel.layer("conv").acs > 0


def _torch_spike_counts(spikes: torch.Tensor, steps: int):
    """(non-zeros, negatives) per step the way ``counters`` folds pending neuron outputs."""
    sign = spikes.reshape(steps, -1).sign()
    net, nnz = sign.sum(dim=1), sign.abs().sum(dim=1)
    return [int(v) for v in nnz], [int(v) for v in (nnz - net) / 2]


@pytest.mark.parametrize("kind", ["binary", "ternary", "scaled", "negative-zero", "real", "zeros"])
@pytest.mark.parametrize("steps", [1, 4])
def test_native_spike_counts_per_step_equal_the_fold(kind, steps):
    spikes = _values(kind, (steps * 3, 7, 5), seed=steps)
    spikes[0, 0, 0] = float("-inf") if kind == "real" else spikes[0, 0, 0]  # an infinity counts by its sign
    assert nonzero.spike_counts(spikes, steps)[:2] == _torch_spike_counts(spikes, steps)


def test_spike_counts_leave_nan_and_other_layouts_to_the_fold():
    spikes = _values("ternary", (4, 30))
    assert nonzero.spike_counts(spikes, 2) is not None
    nan = spikes.clone()
    nan[3, 29] = float("nan")
    assert nonzero.spike_counts(nan, 2) is None
    assert nonzero.spike_counts(spikes.double(), 2) is None
    assert nonzero.spike_counts(spikes.t(), 2) is None


def test_neuron_counts_with_and_without_the_kernel_are_equal(monkeypatch):
    import snntorch as snn

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.fc = nn.Linear(20, 30)
            self.lif = snn.Leaky(beta=0.9, init_hidden=True)

        def forward(self, x):
            return torch.stack([self.lif(self.fc(x[t])) for t in range(x.shape[0])])

    torch.manual_seed(0)
    model = Net().eval()
    x = torch.randn(4, 3, 20) * 2
    results, taken = [], []
    counts = nonzero.spike_counts
    for native in (True, False):

        def spy(spikes, steps, _native=native):
            out = counts(spikes, steps) if _native else None
            taken.append(out is not None)
            return out

        monkeypatch.setattr(nonzero, "spike_counts", spy)
        model.lif.reset_hidden()
        with torch.no_grad(), profile(model) as prof:
            model(x)
        results.append(prof.result())
    assert taken == [True] * 4 + [False] * 4  # the kernel counted the first run's 4 neuron calls
    with_kernel, without = results
    assert with_kernel.layers == without.layers  # the per-step counts included (``LayerProfile.steps``)
    steps = with_kernel.layer("lif").steps
    assert len(steps) == 4 and sum(step.spikes_pos for step in steps) > 0


def test_the_integer_test_agrees_with_torch_at_the_edges():
    values = torch.tensor([0.0, -0.0, 1.0, -3.0, 0.5, 2.0**22 + 0.5, 2.0**23 - 1, 2.0**23, 2.0**23 + 2,
                           1e30, 1e-30, 7.0])
    for k in range(len(values)):
        x = torch.cat([torch.tensor([2.0, 0.0]), values[k:k + 1]])  # never one magnitude with 2 and 0
        counted = nonzero.count_flagged(x, None, integers=True)
        expected = bool((x.abs() - x.abs().floor() == 0).all())
        if counted is not None and counted[0][0] != 0:  # not a spike tensor: the count test applies
            assert counted[1] == expected, float(values[k])
    assert nonzero.count_flagged(torch.tensor([2.0, 3.0]), None)[1] is False  # not asked: not read
