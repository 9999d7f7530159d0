"""The dispatch-level counting mode: sees every aten op run inside the profiled model.

Modelled on ``torch.utils.flop_counter.FlopCounterMode`` and SpikingJelly's ``op_counter``:
a ``TorchDispatchMode`` receives each aten op after autograd, so Python time loops, custom
autograd spike functions, functional calls (``@``, ``einsum``, SDPA) and stateful modules all
just work. The op's handler is looked up once per overload in ``rules`` and cached.
Ops run outside the model's forward (the caller's own tensor code) are not counted.

Leaf fast path. The Python dispatch of an aten op costs several microseconds, and a plain
``nn.Linear``, ``nn.Conv1d/2d/3d``, ``nn.LayerNorm`` or ``nn.BatchNorm1d/2d/3d`` (eval)
dispatches two to six of them. For these exact classes (or subclasses that opt in, see
``leaf_kind``), called with one plain floating-point input, no autocast, not inside a neuron,
the module's counts are taken from its input and parameters on entry, with the same record
functions and the same numbers as the aten path (checked by the tests), and the mode stops
intercepting until the module returns. Anything else takes the aten path. The user's hooks
run outside the counted call (see ``scopes``), so their ops are still seen.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from math import prod

import torch
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import rules
from spikeprof.profiler.counters import Counters
from spikeprof.profiler.scopes import ScopeTracker
from spikeprof.profiler.synaptic import OperandClassifier, conv_record, matmul_record

Handler = Callable[[object, tuple, dict, int], object]

# The dispatch-mode stack, used directly: suspending the mode around every neuron call is hot.
_stack_len = torch._C._len_torch_dispatch_stack
_stack_at = torch._C._get_dispatch_stack_at
_stack_pop = torch._C._pop_torch_dispatch_stack
_stack_push = torch._C._push_on_torch_dispatch_stack


_CONVS = (nn.Conv1d, nn.Conv2d, nn.Conv3d)
_BATCH_NORMS = (nn.BatchNorm1d, nn.BatchNorm2d, nn.BatchNorm3d)
LEAF_KINDS = ("linear", "conv", "layer_norm", "batch_norm", "custom")
_EXACT_LEAVES = {
    nn.Linear: "linear",
    nn.LayerNorm: "layer_norm",
    **dict.fromkeys(_CONVS, "conv"),
    **dict.fromkeys(_BATCH_NORMS, "batch_norm"),
}


def leaf_kind(module: nn.Module) -> str | None:
    """Which entry-time rule counts ``module`` (None: the aten path).

    Exact classes only, since a subclass may compute something else; a subclass whose forward
    does its base class's arithmetic (reshaping around it at most) opts in with the class
    attribute ``spikeprof_leaf = "linear" | "conv" | "layer_norm" | "batch_norm"``.
    ``"custom"``: a module without children whose forward does no products declares its own
    other arithmetic per call, ``spikeprof_counts(self, x) -> {column: (adds, mults)}``
    (columns as ``rules.OTHER_COLUMNS``); it must equal what the aten rules count (test it).
    """
    kind = _EXACT_LEAVES.get(type(module))
    if kind is None:
        kind = getattr(type(module), "spikeprof_leaf", None)
        if kind is not None and kind not in LEAF_KINDS:
            raise SpikeprofError(
                f"{type(module).__name__}.spikeprof_leaf is {kind!r}; valid choices: {', '.join(LEAF_KINDS)}"
            )
        has_children = next(module.children(), None) is not None
        if kind == "custom" and (has_children or not hasattr(module, "spikeprof_counts")):
            raise SpikeprofError(
                f"{type(module).__name__}.spikeprof_leaf is 'custom': it needs a spikeprof_counts method "
                "and no child modules"
            )
    return kind


_any_autocast = torch._C._is_any_autocast_enabled


def _numel(x) -> int:
    if isinstance(x, torch.Tensor):
        return x.numel()
    if isinstance(x, (tuple, list)):
        return sum(_numel(v) for v in x)
    return 0


def _first_tensor(args) -> torch.Tensor | None:
    for a in args:
        if isinstance(a, torch.Tensor):
            return a
    return None


class CountingMode(TorchDispatchMode):
    """Counts every aten op of the profiled model into ``counters``, by innermost module."""

    def __init__(self, scopes: ScopeTracker, counters: Counters, classifier: OperandClassifier, strict: bool):
        super().__init__()
        self.scopes = scopes
        self.counters = counters
        self.classifier = classifier
        self.strict = strict
        self.paused = False
        self.unclassified: dict[tuple[int, str], int] = {}
        self._handlers: dict[object, Handler] = {}
        self._popped = False
        self.leaf_kinds: dict[int, str] = {}  # module index -> entry-time rule (see ``leaf_kind``)

    @classmethod
    def _should_skip_dynamo(cls) -> bool:
        # Skips torch's per-op "disable dynamo" wrapper around __torch_dispatch__ (~10 us an op);
        # the profiler runs eager models, it is not meant to run under torch.compile.
        return False

    def suspend(self, inside_neuron: bool) -> None:
        """Stop intercepting ops while a spiking neuron runs (its ops are counted per neuron).

        Only done when this mode is the innermost dispatch mode; otherwise the ops still come
        here and are skipped by ``_skip_in_neuron``.
        """
        if inside_neuron:
            if not self._popped and self._innermost():
                _stack_pop(None)
                self._popped = True
        elif self._popped:
            _stack_push(self)
            self._popped = False

    def _innermost(self) -> bool:
        n = _stack_len()
        return n > 0 and _stack_at(n - 1) is self

    @contextlib.contextmanager
    def outside(self) -> Iterator[None]:
        """Run bookkeeping ops uncounted, at full speed (popped) when this is the innermost mode."""
        if not self._popped and self._innermost():
            _stack_pop(None)
            try:
                yield
            finally:
                _stack_push(self)
            return
        paused, self.paused = self.paused, True
        try:
            yield
        finally:
            self.paused = paused

    # -- leaf fast path ------------------------------------------------------------------------

    def enter_leaf(self, index: int, module: nn.Module, args: tuple) -> bool:
        """Count a plain Linear / Conv / LayerNorm / eval BatchNorm call from its input and stop
        intercepting until ``exit_leaf``; False (nothing counted) when the aten path must count it."""
        if (
            self._popped
            or self.paused
            or self.scopes.neuron_depth
            or len(args) != 1
            or type(args[0]) is not torch.Tensor
            or _any_autocast()
            or not self._innermost()
        ):
            return False
        x = args[0]
        kind = self.leaf_kinds[index]
        if kind != "custom" and not x.is_floating_point():
            return False
        _stack_pop(None)  # first: the counting's own tensor ops are not the model's
        try:
            if kind == "custom":
                counted = self._leaf_custom(index, module, x)
            elif kind == "linear":
                counted = self._leaf_linear(index, module, x)
            elif kind == "conv":
                counted = self._leaf_conv(index, module, x)
            else:
                counted = self._leaf_norm(index, module, x, kind)
        except BaseException:
            _stack_push(self)
            raise
        if counted:
            self._popped = True
        else:
            _stack_push(self)
        return counted

    def exit_leaf(self) -> None:
        if self._popped:
            _stack_push(self)
            self._popped = False

    def _leaf_linear(self, index: int, module: nn.Linear, x: torch.Tensor) -> bool:
        # aten.linear runs addmm (bias) or mm on the input folded to 2-D, or mv-like for 1-D input:
        # one product (1, M, K) @ (1, K, N) plus, with a bias, one add per output.
        w, bias = module.weight, module.bias
        if x.dim() == 0 or type(w) is not nn.Parameter or self.classifier.param_spike(x) is not None:
            return False
        k, n = w.shape[1], w.shape[0]
        if x.shape[-1] != k:
            return False  # let aten raise its own error
        m = x.numel() // k if k else 0
        a = x.reshape(1, m, k)
        c = self.counters
        c.add_synaptic(index, matmul_record(a, w.t().unsqueeze(0), self.classifier))
        if bias is not None:
            c.add_other(index, rules.ELEMENTWISE, m * n, 0)
        return True

    def _leaf_custom(self, index: int, module: nn.Module, x: torch.Tensor) -> bool:
        counts = module.spikeprof_counts(x)
        if counts is None:
            return False
        for column, (adds, mults) in counts.items():
            if column not in rules.OTHER_COLUMNS:
                raise SpikeprofError(
                    f"{type(module).__name__}.spikeprof_counts returned column {column!r}; valid: "
                    f"{', '.join(rules.OTHER_COLUMNS)}"
                )
            self.counters.add_other(index, column, int(adds), int(mults))
        return True

    def _leaf_norm(self, index: int, module: nn.Module, x: torch.Tensor, kind: str) -> bool:
        if kind == "layer_norm":
            cost = rules.LAYER_NORM
        else:
            if module.training:  # also updates num_batches_tracked: left to the aten path
                return False
            # In eval, batch norm without running statistics normalises with the batch's own.
            batch_stats = module.running_mean is None and module.running_var is None
            cost = rules.BATCH_NORM_TRAIN if batch_stats else rules.BATCH_NORM_EVAL
        n = x.numel()
        self.counters.add_other(index, rules.NORM, cost.adds * n, cost.mults * n)
        return True

    def _leaf_conv(self, index: int, module: nn.Module, x: torch.Tensor) -> bool:
        w = module.weight
        nd = x.dim() - 2
        if (
            module.padding_mode != "zeros"
            or isinstance(module.padding, str)
            or nd != len(module.kernel_size)
            or type(w) is not nn.Parameter
            or x.shape[1] != w.shape[1] * module.groups
        ):
            return False
        stride, padding, dilation = module.stride, module.padding, module.dilation
        out_spatial = tuple(
            (size + 2 * p - d * (k - 1) - 1) // s + 1
            for size, k, s, p, d in zip(x.shape[2:], w.shape[2:], stride, padding, dilation, strict=True)
        )
        if min(out_spatial, default=1) <= 0:
            return False
        groups = module.groups
        record = conv_record(x, w, out_spatial, stride, padding, dilation, False, groups, self.classifier)
        c = self.counters
        c.add_synaptic(index, record)
        if module.bias is not None:
            c.add_other(index, rules.ELEMENTWISE, x.shape[0] * w.shape[0] * math.prod(out_spatial), 0)
        return True

    def __exit__(self, *exc):
        if self._popped:  # an exception inside a neuron or leaf left us popped
            _stack_push(self)
            self._popped = False
        return super().__exit__(*exc)

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        # The hot path of every op: one dict lookup (keyed by OpOverload) before running it.
        handler = self._handlers.get(func)
        stack = self.scopes.stack
        if handler is _run or self.paused or not stack:  # most ops: views, copies, creation
            return func(*args, **kwargs) if kwargs else func(*args)
        if handler is None:
            handler = self._handlers[func] = self._resolve(func)
        return handler(func, args, kwargs or {}, stack[-1])

    # -- handler lookup -------------------------------------------------------------------

    def _resolve(self, func) -> Handler:
        name = rules.base_name(func._overloadpacket.__name__)
        if name in rules.FREE_OPS:
            return _run
        kind = rules.SYNAPTIC.get(name)
        if kind == "matmul":
            return self._matmul
        if kind == "conv":
            return self._conv
        if kind == "sdpa":
            return self._sdpa
        if name in rules.NORM_OPS:
            return self._norm_handler(func, name)
        if name in rules.SOFTMAX_OPS:
            return self._element_handler(rules.SOFTMAX_OPS[name])
        if name in rules.SCALE_OPS:
            return self._scale_or_elementwise(rules.ELEMENT_OPS[name])
        if name in rules.ELEMENT_OPS:
            return self._element_handler(rules.ELEMENT_OPS[name])
        if name in rules.REDUCE_OPS:
            return self._element_handler(rules.REDUCE_OPS[name])
        if torch._C._dispatch_has_kernel_for_dispatch_key(func.name(), "CompositeImplicitAutograd"):
            return self._decompose
        return self._unclassified

    # -- handlers ---------------------------------------------------------------------------

    def _decompose(self, func, args, kwargs, layer):
        with self:
            return func.decompose(*args, **kwargs)

    def _unclassified(self, func, args, kwargs, layer):
        name = func._overloadpacket.__name__
        if self.strict:
            raise SpikeprofError(
                f"op aten.{name} in layer {self.scopes.names[layer]!r} has no counting rule (strict mode)"
            )
        key = (layer, name)
        self.unclassified[key] = self.unclassified.get(key, 0) + 1
        return func(*args, **kwargs)

    def _skip_in_neuron(self, column: str) -> bool:
        # A neuron's own elementwise ops emulate its membrane update, counted per neuron instead.
        return self.scopes.neuron_depth > 0 and column in (rules.ELEMENTWISE, rules.SCALE)

    def _element_handler(self, cost: rules.ElementCost) -> Handler:
        counters = self.counters
        column, adds, mults, basis_in = cost.column, cost.adds, cost.mults, cost.basis == "in"

        def handle(func, args, kwargs, layer):
            out = func(*args, **kwargs)
            if not self._skip_in_neuron(column):
                n = _numel(_first_tensor(args)) if basis_in else _numel(out)
                counters.add_other(layer, column, adds * n, mults * n)
            return out

        return handle

    def _scale_or_elementwise(self, elementwise: rules.ElementCost) -> Handler:
        counters = self.counters

        def handle(func, args, kwargs, layer):
            out = func(*args, **kwargs)
            scalar = any(not isinstance(a, torch.Tensor) or a.numel() == 1 for a in args[:2])
            column = rules.SCALE if scalar else rules.ELEMENTWISE
            if not self._skip_in_neuron(column):
                n = _numel(out)
                counters.add_other(layer, column, elementwise.adds * n, elementwise.mults * n)
            return out

        return handle

    def _norm_handler(self, func, name: str) -> Handler:
        cost = rules.NORM_OPS[name]
        counters = self.counters
        arg_names = [a.name for a in func._schema.arguments]
        # Batch norm: eval or train cost from the call's ``training`` flag.
        training_arg = arg_names.index("training") if "training" in arg_names else None

        def handle(func, args, kwargs, layer):
            out = func(*args, **kwargs)
            c = cost
            if training_arg is not None and len(args) > training_arg and not args[training_arg]:
                c = rules.BATCH_NORM_EVAL
            n = args[0].numel()
            counters.add_other(layer, rules.NORM, c.adds * n, c.mults * n)
            return out

        return handle

    def _matmul(self, func, args, kwargs, layer):
        out = func(*args, **kwargs)
        name = func._overloadpacket.__name__.rstrip("_")
        c = self.counters
        if name in ("mm", "bmm", "mv", "dot"):
            a, b = args[0], args[1]
        else:  # addmm / baddbmm / addmv: (bias, a, b); bias add is elementwise, alpha/beta scale
            a, b = args[1], args[2]
            c.add_other(layer, rules.ELEMENTWISE, out.numel(), 0)
            if kwargs.get("alpha", 1) != 1 or kwargs.get("beta", 1) not in (0, 1):
                c.add_other(layer, rules.SCALE, 0, out.numel())
        if name == "dot":
            a, b = a.unsqueeze(0), b.unsqueeze(1)
        if b.dim() == 1:  # mv / addmv
            b = b.unsqueeze(1)
        if a.dim() == 2:
            a, b = a.unsqueeze(0), b.unsqueeze(0)
        c.add_synaptic(layer, matmul_record(a, b, self.classifier))
        return out

    def _conv(self, func, args, kwargs, layer):
        out = func(*args, **kwargs)
        x, w, bias, stride, padding, dilation, transposed = args[:7]
        groups = args[8] if len(args) > 8 else kwargs.get("groups", 1)
        c = self.counters
        record = conv_record(
            x, w, tuple(out.shape[2:]), stride, padding, dilation, transposed, groups, self.classifier
        )
        c.add_synaptic(layer, record)
        if bias is not None:
            c.add_other(layer, rules.ELEMENTWISE, out.numel(), 0)
        return out

    def _sdpa(self, func, args, kwargs, layer):
        """Fused attention ``softmax(Q K^T * scale + mask) V``: two products, softmax, scale, mask add.

        The softmax output is taken as dense (never a spike tensor). Dropout is not counted.
        """
        out = func(*args, **kwargs)
        q, k, v = args[:3]
        if k.shape[-3:-2] != q.shape[-3:-2] and k.dim() >= 3:  # grouped-query attention: repeat kv heads
            rep = q.shape[-3] // k.shape[-3]
            k, v = k.repeat_interleave(rep, dim=-3), v.repeat_interleave(rep, dim=-3)
        length, dim, source = q.shape[-2], q.shape[-1], k.shape[-2]
        batch = prod(q.shape[:-2])
        qb = q.reshape(batch, length, dim)
        kb = k.reshape(batch, source, dim).transpose(1, 2)
        vb = v.reshape(batch, source, v.shape[-1])
        c = self.counters
        c.add_synaptic(layer, matmul_record(qb, kb, self.classifier))
        c.add_synaptic(layer, matmul_record(None, vb, self.classifier, a_shape=(batch, length, source)))
        scores = batch * length * source
        softmax = rules.SOFTMAX_OPS["_softmax"]
        c.add_other(layer, rules.SOFTMAX, softmax.adds * scores, softmax.mults * scores)
        c.add_other(layer, rules.SCALE, 0, scores)
        positional_mask = args[3] if len(args) > 3 and isinstance(args[3], torch.Tensor) else None
        mask = kwargs.get("attn_mask", positional_mask)
        if mask is not None:
            c.add_other(layer, rules.ELEMENTWISE, scores, 0)
        return out


def _run(func, args, kwargs, layer):
    return func(*args, **kwargs)
