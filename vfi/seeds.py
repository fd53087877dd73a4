"""The episode-seed ranges, declared once.

- ``TRAIN``: what models and calibrations are made from (the detector's data
  set, the super-resolution pairs, the calibration teaching episodes).
- ``DEVELOPMENT``: where methods are tuned and looked at seed by seed (every
  trial, capture test and detector comparison before the test range existed
  ran here: 1000-1099, 2000-2049, 5000-5099, 100000-100199, ...).
- ``TEST``: the headline figures; nobody tunes on them.

A command that evaluates a trained model refuses episodes in ``TRAIN``; a
command that makes training data refuses episodes in ``TEST``. Every result
record names the range its seed lies in.
"""

from __future__ import annotations

from vfi.errors import InputError

TRAIN = range(0, 1_000)
DEVELOPMENT = range(1_000, 200_000)
TEST = range(200_000, 1_000_000)
RANGES = {"train": TRAIN, "development": DEVELOPMENT, "test": TEST}


def split_of(seed: int) -> str:
    for name, r in RANGES.items():
        if seed in r:
            return name
    raise ValueError(f"seed {seed}: outside every declared range (0 to {TEST.stop - 1})")


def _span(first: int, n: int) -> set[str]:
    if first < 0 or first + n > TEST.stop:
        raise InputError(f"--seed {first} with {n} episodes: seeds must lie in [0, {TEST.stop})")
    return {name for name, r in RANGES.items() if first < r.stop and first + n > r.start}


def check_evaluation_seeds(first: int, n: int, option: str = "--seed") -> str:
    """The range of an evaluation's episodes ``first .. first + n - 1``; a
    clear error if any is a training seed or the span crosses ranges."""
    names = _span(first, n)
    if "train" in names:
        raise InputError(f"{option} {first}: episodes {first}-{first + n - 1} overlap the training seeds "
                         f"{TRAIN.start}-{TRAIN.stop - 1}; evaluate on development ({DEVELOPMENT.start}-"
                         f"{DEVELOPMENT.stop - 1}) or test ({TEST.start}-{TEST.stop - 1}) seeds")
    if len(names) > 1:
        raise InputError(f"{option} {first}: episodes {first}-{first + n - 1} straddle the development and test "
                         f"ranges (test starts at {TEST.start})")
    return names.pop()


def check_training_seeds(first: int, n: int, option: str = "--seed") -> None:
    """A clear error if training data would be drawn from test seeds."""
    if "test" in _span(first, n):
        raise InputError(f"{option} {first}: episodes {first}-{first + n - 1} reach the test seeds "
                         f"({TEST.start} on); training data may not be drawn from them")
