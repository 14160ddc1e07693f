"""Scenario seed streams: what a learner trains on is never what it is evaluated on.

An episode of ``Solo12Footstep-v0`` is a function of its reset seed (its command, friction,
mass, pushes and terrain all come from it). Evaluation seeds are the ones a user types,
``solostep evaluate --seed S --episodes N``: ``S … S + N − 1``, each within
``[0, MAX_SEED]`` (``MAX_SEED = 2**32 − 1``, checked by :mod:`train.checks`). Every command
that learns from episodes resets its envs in the *training stream* instead:

- ``solostep collect --seed S``: the expert's episodes ``training_seed(S), training_seed(S + 1), …``;
- ``solostep train dagger``: the rollouts of every round;
- ``solostep train ppo|residual-ppo --seed S``: training env ``i`` starts from
  ``training_seed(S + i)`` (SB3 re-seeds nothing after that: later episodes continue that
  env's generator), and the periodic evaluation that picks ``best/`` runs
  ``training_seed(eval_seed + j)``.

``training_seed(s) = TRAINING_SEED_BASE + s`` with ``TRAINING_SEED_BASE = MAX_SEED + 1``, so
every training seed lies above every seed an evaluation accepts: the two streams are disjoint
by construction, whatever seeds either command is given.
"""

from __future__ import annotations

from .checks import MAX_SEED

__all__ = ["TRAINING_SEED_BASE", "is_training_seed", "training_seed", "training_seeds"]

#: first seed of the training stream: one above the largest evaluation seed
TRAINING_SEED_BASE = MAX_SEED + 1


def training_seed(seed: int) -> int:
    """The reset seed of training episode ``seed`` (``seed >= 0``): above every evaluation seed."""
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"training seed index must be >= 0, got {seed}")
    return TRAINING_SEED_BASE + seed


def training_seeds(first: int, count: int) -> range:
    """The reset seeds of training episodes ``first … first + count − 1`` (a lazy range)."""
    return range(training_seed(first), training_seed(first) + int(count))


def is_training_seed(seed: int) -> bool:
    """Whether a reset seed belongs to the training stream (evaluation never uses one)."""
    return int(seed) >= TRAINING_SEED_BASE
