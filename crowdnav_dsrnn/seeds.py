"""The seed splits: which episodes are validation, test and training.

Every episode is fixed by its seed, so the splits are disjoint seed ranges (the reference code's
convention): validation 0..999 (training-time validation 0..99, re-validation 100..999), test
case k = seed ``TEST_SEED_OFFSET + k`` (1000..1999), training env i starts from
``TRAIN_SEED_BASE + i`` (2000..).
"""

from __future__ import annotations

TEST_SEED_OFFSET = 1000
"""Seed of test case 0."""
MAX_TEST_CASES = 1000
"""Test cases 0..999 (seeds 1000..1999); seeds from TRAIN_SEED_BASE belong to training."""
TRAIN_SEED_BASE = TEST_SEED_OFFSET + MAX_TEST_CASES
"""Training env i starts from seed TRAIN_SEED_BASE + i."""
REVALIDATION_SEED0 = 100
"""First seed of the re-validation episodes (seeds 0..99 are training-time validation)."""
MAX_REVALIDATION = TEST_SEED_OFFSET - REVALIDATION_SEED0
"""Re-validation seeds stay below the first test seed."""


def case_seed(case: int) -> int:
    """Seed of test case ``case``."""
    return TEST_SEED_OFFSET + case


def case_seeds(first_case: int, episodes: int) -> list[int]:
    """Seeds of test cases ``first_case .. first_case + episodes - 1``.

    Raises
    ------
    ValueError
        For a negative first case, no episode, or cases past ``MAX_TEST_CASES - 1``.
    """
    if first_case < 0 or episodes < 1:
        raise ValueError(f"need first_case >= 0 and episodes >= 1, got {first_case}, {episodes}")
    if first_case + episodes > MAX_TEST_CASES:
        raise ValueError(f"test cases stop at {MAX_TEST_CASES - 1} (seeds {TEST_SEED_OFFSET}.."
                         f"{TEST_SEED_OFFSET + MAX_TEST_CASES - 1}); seeds from {TRAIN_SEED_BASE} are "
                         f"training seeds")
    return [case_seed(first_case + k) for k in range(episodes)]
