"""Bernoulli rate coding of images into spike trains (the paper's Section 3.2 input encoding)."""

from __future__ import annotations

import ctypes

import torch
from torch import nn

from spikeprof.nets import native


class BernoulliRateEncoder(nn.Module):
    """Encode images as T independent Bernoulli spike trains.

    ``encoder(x)`` with ``x`` of shape ``(B, ...)`` returns float spikes in {0, 1} of shape
    ``(T*B, ...)``: step t occupies rows ``t*B .. t*B+B-1`` (the time-batched layout the spiking
    nets use). Each element fires at each step independently with probability equal to its
    intensity, as ``snntorch.spikegen.rate`` does: ``x / 255`` for a raw uint8 image (the nets'
    input), ``x`` itself for float intensities in [0, 1].

    Randomness: by default the global torch RNG (so ``torch.manual_seed`` makes training
    reproducible). ``seed(s)`` switches to a private ``torch.Generator`` seeded with ``s``, so
    evaluation rollouts give the same spikes, and hence the same actions, for the same seed
    whatever else used the global RNG; ``seed(None)`` goes back to the global RNG.
    """

    def __init__(self, num_steps: int):
        super().__init__()
        if num_steps < 1:
            raise ValueError(f"num_steps must be >= 1, got {num_steps}")
        self.num_steps = int(num_steps)
        self.generator: torch.Generator | None = None
        self._seed: int | None = None

    def extra_repr(self) -> str:
        return f"num_steps={self.num_steps}, seed={self._seed}"

    def seed(self, seed: int | None) -> None:
        """Use a private generator seeded with ``seed`` (``None``: the global RNG)."""
        self._seed = seed
        self.generator = None
        if seed is not None:
            self.generator = torch.Generator()
            self.generator.manual_seed(int(seed))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """Spikes (float32, {0, 1}) ``[T*B, ...]`` from a raw uint8 image or float intensities in [0, 1]."""
        if image.dtype == torch.uint8:
            return self._encode_uint8(image)
        return self._encode_intensity(image)

    def _encode_uint8(self, image: torch.Tensor) -> torch.Tensor:
        # Spike iff a uniform 32-bit integer r (signed) is below x * (2^32 - 1) / 255 - 2^31:
        # P = x / 255 * (1 - 2^-32), finer than a float32 uniform's 2^-24 grid, from half the
        # random draws (two 32-bit samples per 64-bit draw): about twice as fast as torch.rand.
        count = self.num_steps * image.numel()
        gen = self.generator
        device = gen.device if gen is not None else image.device
        if device.type == "cpu" and image.device.type == "cpu" and native_rng_ok():
            return _encode_native(image, self.num_steps, gen or torch.default_generator)
        bits = torch.empty((count + 1) // 2, dtype=torch.int64, device=device)
        bits.random_(-(2**63), 2**63 - 1, generator=gen)
        draws = bits.view(torch.int32)[:count].view(self.num_steps, *image.shape).to(image.device)
        threshold = (image.to(torch.int64) * _UINT8_STEP - 2**31).to(torch.int32)
        spikes = torch.empty(draws.shape, dtype=torch.float32, device=image.device)
        return torch.lt(draws, threshold, out=spikes).flatten(0, 1)

    def _encode_intensity(self, intensity: torch.Tensor) -> torch.Tensor:
        shape = (self.num_steps, *intensity.shape)
        gen = self.generator
        device = gen.device if gen is not None else intensity.device
        uniform = torch.rand(shape, generator=gen, device=device, dtype=intensity.dtype).to(intensity.device)
        # Comparison written into the uniform buffer: one [T, B, ...] allocation, not three.
        return torch.lt(uniform, intensity, out=uniform).flatten(0, 1)


_UINT8_STEP = 16843009  # (2**32 - 1) / 255, exactly

def _encode_native(image: torch.Tensor, steps: int, gen: torch.Generator) -> torch.Tensor:
    """``_encode_uint8`` in one C pass (``native.rate_encode_u8``): draws the same mt19937 numbers as
    ``random_`` from the generator's state and leaves ``gen`` where ``random_`` leaves it."""
    state = gen.get_state()
    image = image.contiguous()
    spikes = torch.empty((steps, *image.shape), dtype=torch.float32)
    native.lib().rate_encode_u8(steps, image.numel(), ctypes.c_void_p(image.data_ptr()),
                                ctypes.c_void_p(state.data_ptr()), ctypes.c_void_p(spikes.data_ptr()))
    gen.set_state(state)
    return spikes.flatten(0, 1)


_RNG_OK: bool | None = None


def native_rng_ok() -> bool:
    """Whether the C encoder is built and reproduces torch's draws (checked once, on a private
    generator: spikes and the generator's next draws, against ``random_``)."""
    global _RNG_OK
    if _RNG_OK is None:
        _RNG_OK = False
        if native.lib() is not None:
            image = torch.arange(256, dtype=torch.uint8).repeat(13)[:3001]  # odd: half an int64 left over
            mine, theirs = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
            for _ in range(3):  # 3 x 15,005 draws: several twists of the 624-word state
                got = _encode_native(image, 5, mine)
                bits = torch.empty((5 * 3001 + 1) // 2, dtype=torch.int64).random_(-(2**63), 2**63 - 1,
                                                                                 generator=theirs)
                threshold = (image.to(torch.int64) * _UINT8_STEP - 2**31).to(torch.int32)
                want = torch.lt(bits.view(torch.int32)[: 5 * 3001].view(5, 3001), threshold).float()
                if not torch.equal(got, want.flatten(0, 1)):
                    return False
            _RNG_OK = torch.equal(mine.get_state(), theirs.get_state())
    return _RNG_OK and native.usable()


def encoders(model: nn.Module) -> list[BernoulliRateEncoder]:
    """The rate encoders inside ``model``, in module order (none for a non-spiking model)."""
    return [m for m in model.modules() if isinstance(m, BernoulliRateEncoder)]


def seed_encoders(model: nn.Module, seed: int | None) -> int:
    """Seed every rate encoder inside ``model`` (see ``BernoulliRateEncoder.seed``); return how many.

    A no-op (returns 0) for non-spiking models, so callers need not check the variant.
    """
    found = encoders(model)
    for module in found:
        module.seed(seed)
    return len(found)


def generator_states(model: nn.Module) -> list[torch.Tensor]:
    """The private generators' states of ``model``'s rate encoders, in module order (see
    :func:`seed_encoders`; an encoder on the global RNG has none to give and raises ValueError)."""
    found = encoders(model)
    if any(m.generator is None for m in found):
        raise ValueError("an encoder draws from the global torch RNG")
    return [m.generator.get_state() for m in found]


def set_generator_states(model: nn.Module, states: list[torch.Tensor]) -> None:
    """Put back :func:`generator_states` (the encoders must already have private generators)."""
    found = encoders(model)
    if len(found) != len(states) or any(m.generator is None for m in found):
        raise ValueError(f"{len(states)} encoder states for {len(found)} seeded encoders")
    for module, state in zip(found, states, strict=True):
        module.generator.set_state(state)
