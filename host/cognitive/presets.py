"""Evolution presets: `thesis` is table 5.1 and algorithm 1 exactly; `default` adds what the field
has used since (elitism, tournament selection, parsimony pressure, several trials).

Later benchmarks compare the two on time to a gait, so both share the genome codec, the
credit-assignment block selection and the block-boundary crossover.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace


@dataclass(frozen=True)
class Preset:
    """Attributes:
        name: preset name.
        population: individuals per generation (thesis: 100).
        selection: "remainder" (remainder stochastic sampling on aptitude = eval / mean) or
            "tournament".
        tournament_size: entrants per tournament (selection == "tournament").
        credit_assignment: select every functional block separately (fig. 3.10).
        elitism: best individuals copied unchanged into the next generation (thesis: 0).
        crossover_rate: probability a pair is crossed (thesis: 0.6).
        mutation_rate: per-gene probability of a fresh value (thesis: 0.001).
        height: program tree height (thesis: 10, p = 1023 genes).
        parsimony: fitness-range fraction charged for the largest live program (0: none).
        trials: evaluations per individual, passed to the evaluator, which averages them.
    """

    name: str
    population: int = 100
    selection: str = "remainder"
    tournament_size: int = 3
    credit_assignment: bool = True
    elitism: int = 0
    crossover_rate: float = 0.6
    mutation_rate: float = 0.001
    height: int = 10
    parsimony: float = 0.0
    trials: int = 1

    def __post_init__(self) -> None:
        if self.population < 2:
            raise ValueError("population must be >= 2")
        if self.selection not in ("remainder", "tournament"):
            raise ValueError(f"selection must be 'remainder' or 'tournament', got {self.selection!r}")
        if not 0 <= self.elitism < self.population:
            raise ValueError("elitism must be in [0, population)")
        if not (0 <= self.crossover_rate <= 1 and 0 <= self.mutation_rate <= 1):
            raise ValueError("crossover_rate and mutation_rate are probabilities in [0, 1]")
        if self.trials < 1:
            raise ValueError("trials must be >= 1")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Preset":
        return cls(**d)

    def with_(self, **changes) -> "Preset":
        return replace(self, **changes)


THESIS = Preset(name="thesis")
DEFAULT = Preset(name="default", selection="tournament", tournament_size=3, elitism=2,
                 parsimony=0.05, trials=3)
PRESETS = {"thesis": THESIS, "default": DEFAULT}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}: choose one of {', '.join(PRESETS)}") from None
