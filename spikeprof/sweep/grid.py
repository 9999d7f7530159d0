"""What a sweep is: its grid (variants x seeds), the settings every trial shares, and its folder.

A sweep folder (``--out``) holds:

- ``sweep.json``: the sweep's configuration (:meth:`SweepSpec.to_json`): variants, seeds, scenario,
  preset, evaluation episodes and every DQN hyperparameter. A rerun must give the same
  configuration, except that it may add seeds or variants; anything else is refused before
  anything is written (:func:`check_folder`);
- ``trials/<variant>-s<seed>/``: one folder per trial, the unit of work (:mod:`spikeprof.sweep.trial`);
- the tables and figures of :mod:`spikeprof.sweep.aggregate` (``sweep.csv``, ``aggregate.csv``, ...);
- ``.tune/``: Ray Tune's own files of the last run (error files of failed attempts); nothing reads
  them back: what is finished is read from the trial folders.
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from spikeprof.errors import SpikeprofError, check_choice, check_positive, check_seed
from spikeprof.files import atomic_write_text, json_text
from spikeprof.rl.config import DQNConfig, get_config

SWEEP_JSON = "sweep.json"
TRIALS = "trials"
#: The sweep settings a rerun must repeat exactly (the keys of ``sweep.json`` that define the trials).
IDENTITY = ("variants", "seeds", "scenario", "preset", "episodes", "episode_seed", "dqn")
#: The keys that may grow between runs (more seeds, more variants).
GRID = ("variants", "seeds")
#: The most trials (variants x seeds) one sweep may have: more is refused before anything starts.
MAX_TRIALS = 10_000


@dataclass(frozen=True)
class Trial:
    """One variant trained with one seed: the grid's cell. ``name`` is its folder's name."""

    variant: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.variant}-s{self.seed}"


@dataclass(frozen=True)
class SweepSpec:
    """Everything that defines a sweep's trials.

    Each trial trains ``variant`` with ``seed`` on ``scenario`` at ``preset`` with the
    hyperparameters ``dqn``, then evaluates and profiles its final checkpoint greedily over
    ``episodes`` episodes, episode i reset with seed ``episode_seed + i`` (the same test scenarios
    for every trial, so seeds and variants can be compared pairwise).
    """

    variants: tuple[str, ...]
    seeds: tuple[int, ...]
    scenario: str
    preset: str
    episodes: int
    dqn: DQNConfig
    episode_seed: int = 0

    @property
    def trials(self) -> list[Trial]:
        """The grid, seed-major (every variant of seed 0 first): a sweep stopped early has whole seeds."""
        return [Trial(v, s) for s in self.seeds for v in self.variants]

    def to_json(self) -> dict[str, Any]:
        """The ``sweep.json`` content."""
        from spikeprof import __version__

        return {"variants": list(self.variants), "seeds": list(self.seeds), "scenario": self.scenario,
                "preset": self.preset, "episodes": self.episodes, "episode_seed": self.episode_seed,
                "dqn": dataclasses.asdict(self.dqn), "spikeprof_version": __version__}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SweepSpec:
        """The spec stored by :meth:`to_json`."""
        return cls(tuple(data["variants"]), tuple(int(s) for s in data["seeds"]), data["scenario"],
                   data["preset"], int(data["episodes"]), DQNConfig(**data["dqn"]), int(data["episode_seed"]))


def parse_variants(text: str) -> tuple[str, ...]:
    """``"ann,ssa,ttsa"`` -> ``("ann", "ssa", "ttsa")``; unknown, repeated or no variant: SpikeprofError."""
    from spikeprof.nets import VARIANTS

    names = tuple(part.strip() for part in text.split(","))
    if not text.strip() or any(not n for n in names):
        raise SpikeprofError(f"--variants needs comma-separated variant names, got {text!r}; "
                             f"valid: {', '.join(VARIANTS)}")
    for name in names:
        check_choice("variant", name, VARIANTS)
    _refuse_repeats("variant", names)
    return names


_SEED_ITEM = re.compile(r"^([0-9]{1,20})(?:-([0-9]{1,20}))?$")


def parse_seeds(text: str, limit: int = MAX_TRIALS) -> tuple[int, ...]:
    """``"0-4"`` -> ``(0, 1, 2, 3, 4)``; ``"0,2,7-8"`` -> ``(0, 2, 7, 8)``.

    Empty, descending (``4-1``), non-numeric or repeated seeds, or more than ``limit`` seeds
    (:data:`MAX_TRIALS`): SpikeprofError. Linear in the number of seeds; a range is counted before
    it is expanded, so ``0-99999999999`` is refused at once.
    """
    seeds: list[int] = []
    for item in text.split(","):
        match = _SEED_ITEM.match(item.strip())
        if match is None:
            raise SpikeprofError(f"--seeds takes non-negative integers and ranges like 0-4 or 0,2,5, "
                                 f"got {_short(text)!r}")
        first = int(match.group(1))
        last = int(match.group(2)) if match.group(2) is not None else first
        if last < first:
            raise SpikeprofError(f"--seeds range {item.strip()!r} is empty (it counts down); "
                                 f"write {last}-{first}")
        if len(seeds) + last - first + 1 > limit:
            raise SpikeprofError(f"--seeds {_short(text)} gives more than {limit} seeds; a sweep has at "
                                 f"most {MAX_TRIALS} trials (variants x seeds)")
        seeds.extend(range(first, last + 1))
    _refuse_repeats("seed", seeds)
    return tuple(seeds)


def _short(text: str, limit: int = 60) -> str:
    """``text`` on one line (line breaks as spaces), cut to ``limit`` characters for an error line."""
    text = " ".join(text.splitlines())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _refuse_repeats(kind: str, values: Any) -> None:
    """Refuse repeated values (linear: one pass with a set); the message names the first few."""
    seen: set[Any] = set()
    repeated: dict[Any, None] = {}
    for value in values:
        if value in seen:
            repeated[value] = None
        seen.add(value)
    if repeated:
        shown = sorted(repeated)
        more = f", ... ({len(shown)} in all)" if len(shown) > 10 else ""
        raise SpikeprofError(f"repeated {kind}(s): {', '.join(map(str, shown[:10]))}{more}")


def make_spec(variants: str, seeds: str, scenario: str, preset: str, episodes: int,
              episode_seed: int = 0, **overrides: Any) -> SweepSpec:
    """Validate the command line's values and build the spec; ``overrides`` are DQNConfig fields
    (None: the preset's value)."""
    from spikeprof.sim.presets import SCENARIOS

    spec_variants, spec_seeds = parse_variants(variants), parse_seeds(seeds)
    if len(spec_variants) * len(spec_seeds) > MAX_TRIALS:
        raise SpikeprofError(f"{len(spec_variants)} variants x {len(spec_seeds)} seeds is "
                             f"{len(spec_variants) * len(spec_seeds)} trials; a sweep has at most "
                             f"{MAX_TRIALS}")
    check_choice("env", scenario, SCENARIOS)
    check_positive("episodes", episodes)
    check_seed(episode_seed, "--episode-seed")
    return SweepSpec(spec_variants, spec_seeds, scenario, preset, episodes, get_config(preset, **overrides),
                     episode_seed)


def read_spec(out: Path) -> SweepSpec:
    """The spec in ``out/sweep.json``; a folder without one (or a damaged one): SpikeprofError."""
    from spikeprof.files import read_json

    path = out / SWEEP_JSON
    if not path.is_file():
        raise SpikeprofError(f"{out} is not a sweep folder (no {SWEEP_JSON})")
    data = read_json(path, "sweep configuration")
    try:
        return SweepSpec.from_json(data)
    except (KeyError, TypeError, ValueError) as exc:
        raise SpikeprofError(f"{path} is not a sweep configuration: {type(exc).__name__}: {exc}") from None


def check_folder(out: Path, spec: SweepSpec) -> bool:
    """Refuse an ``out`` that holds another sweep, or other files; True when it holds this sweep.

    This sweep: the same trial settings (scenario, preset, episodes, DQN hyperparameters) and a
    grid that keeps every variant and seed it had (a rerun may add seeds or variants: the
    finished trials stay valid). Reads only: nothing is written (the command writes
    ``sweep.json`` once every check passed).
    """
    if out.exists() and not out.is_dir():
        raise SpikeprofError(f"--out is a file, not a folder: {out}")
    if not out.exists():
        return False
    if not (out / SWEEP_JSON).exists():
        if any(out.iterdir()):
            raise SpikeprofError(f"--out {out} is not empty and holds no {SWEEP_JSON}; "
                                 "use an empty or new folder")
        return False
    stored = read_spec(out).to_json()
    wanted = spec.to_json()
    for key in IDENTITY:
        if key in GRID:
            dropped = [v for v in stored[key] if v not in wanted[key]]
            if dropped:
                raise SpikeprofError(f"--out {out} holds a sweep with {key} {json.dumps(stored[key])}; "
                                     f"a rerun may add {key}, not drop {', '.join(map(str, dropped))}")
        elif stored[key] != wanted[key]:
            return _refuse_other(out, key, stored[key], wanted[key])
    return True


def _refuse_other(out: Path, key: str, stored: Any, wanted: Any) -> bool:
    if key == "dqn":
        key, (stored, wanted) = next((f"dqn {k}", (v, wanted[k])) for k, v in stored.items()
                                     if wanted[k] != v)
    raise SpikeprofError(f"--out {out} holds a different sweep ({key} {json.dumps(stored)}, not "
                         f"{json.dumps(wanted)}); rerun it as it was started or use another --out")


def write_spec(out: Path, spec: SweepSpec) -> None:
    """Create ``out`` and ``out/trials`` and write ``sweep.json`` with the code versions of its trials
    (``code_versions``: {version: [trial names]}, trials that recorded none under ``unknown``)."""
    out.mkdir(exist_ok=True)
    (out / TRIALS).mkdir(exist_ok=True)
    versions: dict[str, list[str]] = {}
    for name, version in trial_versions(out, spec).items():
        versions.setdefault(version, []).append(name)
    atomic_write_text(out / SWEEP_JSON, json_text({**spec.to_json(), "code_versions": versions}))


UNKNOWN_VERSION = "unknown"  # a trial.json from before trials recorded their code version


def trial_versions(out: Path, spec: SweepSpec) -> dict[str, str]:
    """{trial name: the code version its ``trial.json`` records} for the trials of ``spec`` that
    started (``unknown`` where a trial recorded none)."""
    from spikeprof.sweep.trial import read_status

    found = {}
    for trial in spec.trials:
        status = read_status(trial_folder(out, trial))
        if status:
            found[trial.name] = str(status.get("code_version") or UNKNOWN_VERSION)
    return found


def check_versions(out: Path, spec: SweepSpec, current: str, *, allow_mixed: bool = False) -> None:
    """Refuse (one-line SpikeprofError) a sweep whose started trials were trained by another code
    version than ``current`` (``sweep.version.code_version``), unless ``allow_mixed``."""
    others: dict[str, list[str]] = {}
    for name, version in trial_versions(out, spec).items():
        if version != current:
            others.setdefault(version, []).append(name)
    if others and not allow_mixed:
        listed = "; ".join(f"{', '.join(_short_list(names))} by {version}"
                           for version, names in others.items())
        raise SpikeprofError(f"{out}: trials were trained by other code ({listed}; this code is "
                             f"{current}): a sweep does not mix code versions; remove those trial folders "
                             "to train them again, or pass --allow-mixed-versions")


def _short_list(names: list[str], limit: int = 6) -> list[str]:
    return names if len(names) <= limit else [*names[:limit], f"and {len(names) - limit} more"]


def trial_folder(out: Path, trial: Trial) -> Path:
    """The folder of ``trial`` in the sweep folder ``out``."""
    return out / TRIALS / trial.name
