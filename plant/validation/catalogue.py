"""The candidate library: every effect the validator knows, in one list."""

from __future__ import annotations

from plant.validation.effects_elec import ELECTRICAL
from plant.validation.effects_mech import MECHANICAL
from plant.validation.library import Candidate


def catalogue() -> list[Candidate]:
    """All candidates, simplest first."""
    return sorted((*MECHANICAL, *ELECTRICAL), key=lambda c: c.rank)


def by_key() -> dict[str, Candidate]:
    return {c.key: c for c in catalogue()}
