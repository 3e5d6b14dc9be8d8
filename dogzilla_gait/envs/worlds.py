"""The four kinds of world a benchmark scores on, and the episode seeds it draws them with.

A kind is the env keywords that make it (``randomize``, ``randomize_options``,
``disturbances``); a held-out episode is one env reset with one seed, which draws the
world (and, in the command envs, the command) from the env's generator:

- ``flat``: the nominal model, no randomisation, no disturbance;
- ``randomized``: domain randomisation only (:class:`~.randomization.SimOptions` ranges);
- ``disturbed``: the disturbances of :class:`~.randomization.DisturbanceRanges`' defaults
  (slopes, pushes, payloads, floor friction, battery sag, latency), flat floor;
- ``rough``: a rough floor (bumps 5-15 mm peak to valley) and pushes, nothing else.

Seeds: training uses episode seeds below :data:`TRAINING_SEED_LIMIT` (900 000; the
residual bench's fixed worlds in :data:`~.randomization.HELD_OUT_WORLDS` sit at 900 000
to 900 999), held-out episodes use seeds from :data:`HELD_OUT_SEED_BASE` (10**6) up, one
block of :data:`SEEDS_PER_KIND` per kind, so no held-out episode repeats a training one
or another kind's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Optional, Tuple

from dogzilla_gait.envs.randomization import DisturbanceRanges, SimOptions, named
from dogzilla_gait.errors import ConfigError

TRAINING_SEED_LIMIT = 900_000
HELD_OUT_SEED_BASE = 10**6
SEEDS_PER_KIND = 100_000
ROUGH_BUMP_MM = (5.0, 15.0)


@dataclass(frozen=True)
class WorldKind:
    """A named kind of world: the env keywords that make it.

    Attributes:
        name: what tables call it.
        randomize: draw the domain randomisation every episode.
        disturbances: the ranges a disturbed world is drawn from (None: undisturbed).
        randomize_options: the randomisation's ranges (None: the defaults).
    """

    name: str
    randomize: bool = False
    disturbances: Optional[DisturbanceRanges] = None
    randomize_options: Optional[SimOptions] = None

    def env_kwargs(self) -> Dict[str, Any]:
        """The keywords of ``gym.make`` (any DOGZILLA env) that give this kind of world."""
        return {
            "randomize": self.randomize,
            "randomize_options": self.randomize_options,
            "disturbances": self.disturbances,
        }


_PUSHES = DisturbanceRanges()  # the default push sizes and intervals

WORLD_KINDS: Tuple[WorldKind, ...] = (
    WorldKind("flat"),
    WorldKind("randomized", randomize=True),
    WorldKind("disturbed", disturbances=DisturbanceRanges()),
    WorldKind(
        "rough",
        disturbances=DisturbanceRanges.none().replace(
            rough_bump_mm=ROUGH_BUMP_MM,
            push_impulse_ns=_PUSHES.push_impulse_ns,
            push_interval_s=_PUSHES.push_interval_s,
        ),
    ),
)


def world_kind(name: str) -> WorldKind:
    """The world kind called ``name`` (ConfigError if there is none)."""
    return named(WORLD_KINDS, name, "world kind")


def held_out_seeds(name: str, count: int) -> Tuple[int, ...]:
    """The first ``count`` held-out episode seeds of world kind ``name`` (see the module).

    Raises:
        ConfigError: an unknown kind, or ``count`` outside 1 to SEEDS_PER_KIND.
    """
    index = WORLD_KINDS.index(world_kind(name))
    if not 1 <= count <= SEEDS_PER_KIND:
        raise ConfigError(
            f"held-out seed count {count} is outside 1 to {SEEDS_PER_KIND}", "ask for fewer"
        )
    start = HELD_OUT_SEED_BASE + index * SEEDS_PER_KIND
    return tuple(range(start, start + count))


def check_training_seed(seed: int) -> int:
    """``seed`` if it may seed a training episode (0 <= seed < TRAINING_SEED_LIMIT).

    Raises:
        ConfigError: it would draw a held-out world.
    """
    if not 0 <= int(seed) < TRAINING_SEED_LIMIT:
        raise ConfigError(
            f"training seed {seed} is outside 0 to {TRAINING_SEED_LIMIT - 1}",
            f"keep training seeds below {TRAINING_SEED_LIMIT}: held-out worlds use the rest",
        )
    return int(seed)
