"""Ensembles of trainings: the members (seeds × a grid of settings) and their spread.

An ensemble is one training configuration run once per member, each member the base
configuration with its own overrides (`KEY=VALUE`, as `load_config` takes them): a
seed and, optionally, one value of each grid key. Members differ only in what they
override, so the spread of their figures over the members measures how much the
trained model depends on what training left to chance (the seed) or to choice (the
grid): the model's uncertainty as an ensemble states it.
"""

import dataclasses
import itertools
import math

__all__ = ["FIGURES", "Member", "ensemble_spread", "members", "spread"]

FIGURES = ("load_position_rmse_m", "drone_position_rmse_m", "tension_drone_rel_rmse", "tension_load_rel_rmse",
           "final_loss")
"""The figures of a member's `metrics.json` an ensemble's spread is reported for."""


@dataclasses.dataclass(frozen=True)
class Member:
    """One member: `index` (0 … M-1), `seed`, and `settings`: the grid's `KEY=VALUE`
    overrides, in the grid's order (empty without a grid)."""

    index: int
    seed: int
    settings: tuple[tuple[str, str], ...] = ()

    @property
    def overrides(self) -> list[str]:
        """The member's overrides of the base configuration (`load_config`)."""
        return [f"seed={self.seed}", *(f"{k}={v}" for k, v in self.settings)]

    def name(self, width: int = 3) -> str:
        """Its run folder's name: `member_003`."""
        return f"member_{self.index:0{width}d}"


def members(seeds, grid: dict[str, list[str]] | None = None) -> list[Member]:
    """Every member of the seeds × the grid (`{key: [value, ...]}`, values as TOML
    literals), the seed varying fastest: member `k` is seed `seeds[k % S]` at grid point
    `k // S` (grid keys varying in their order, the last fastest)."""
    grid = grid or {}
    points = list(itertools.product(*[[(k, v) for v in vs] for k, vs in grid.items()])) or [()]
    return [Member(index=i * len(seeds) + j, seed=int(s), settings=tuple(p))
            for i, p in enumerate(points) for j, s in enumerate(seeds)]


def spread(values) -> dict:
    """The spread of one figure over the members: `n` (the members that have it: a
    failed member or a missing figure is left out), `mean`, `std` (sample standard
    deviation, ddof = 1; 0 for one member), `min`, `max`; all None but `n` = 0 when no
    member has it."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if not v:
        return {"n": 0, "mean": None, "std": None, "min": None, "max": None}
    mean = sum(v) / len(v)
    std = math.sqrt(sum((x - mean) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else 0.0
    return {"n": len(v), "mean": mean, "std": std, "min": min(v), "max": max(v)}


def ensemble_spread(rows: list[dict], figures=FIGURES) -> dict:
    """`{figure: spread(...)}` over `rows` (each member's figures, a dict; None for a
    failed member)."""
    return {f: spread([(r or {}).get(f) for r in rows]) for f in figures}
