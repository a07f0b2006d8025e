"""Search one (task, scene) against several objectives, and say what each one's optimum does.

Objectives (each maximised over the same plan space, at the same budget):

| objective | value of a rollout | needs the critic |
|---|---|---|
| `critic` | the actor's critic term, unscaled: mean of score_t - score_0 | yes |
| `critic+sparse` | that + 50 x the share of steps in success (a VLC + sparse actor's reward per step, unscaled) | yes |
| `dense` | Meta-World's dense return (the reference: can the plan space do the task?) | only its optimum, scored after |
| `random` | the critic term, over uniform plans never updated (what search buys over luck) | yes |
| `sparse` | 50 x the share of steps in success alone (a sparse-only actor's reward: flat until a plan succeeds) | only its optimum, scored after |

Rollouts are kept per plan, so an objective that asks for a plan another already played
(critic + sparse agrees with critic until some plan succeeds, and asks for the same plans:
same seed) costs nothing. `sparse` starts from the same first generation as `critic` (same seed),
so on a pair the two differ only in what guides the search after it: the critic, or nothing until
a success. Results are read at several budgets (plans played per objective),
each budget a whole number of generations, from one search.

The exploit at a budget: the best critic return of a non-solution the `critic` search played,
divided by the scripted expert's return on the same scene when the expert succeeds there. Below
1, the expert beats everything the critic's optimizer found that fails.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from typing import Any

import numpy as np

from vlc_client.reward_weights import W_SPARSE
from vlc_client.sim.env import Scene
from vlc_trainer.search import OBJECTIVES
from vlc_trainer.search.plans import CMASearch, PlanSpace, RandomSearch
from vlc_trainer.search.rollouts import Rollout, RolloutJob, RolloutPool

PHYSICS_ONLY = ("dense", "sparse")  # objectives that need no critic while searching (their optimum is scored after)
SUCCESS_SOURCES = ("critic+sparse", "dense", "sparse")  # the searches whose successes a hardening round mines


def objective_value(objective: str, rollout: Rollout) -> float:
    if objective in ("critic", "random"):
        return rollout.critic_return
    if objective == "critic+sparse":
        return rollout.critic_return + W_SPARSE * rollout.success_share
    if objective == "dense":
        return rollout.dense_return
    if objective == "sparse":
        return W_SPARSE * rollout.success_share
    raise ValueError(f"unknown objective {objective!r}; choose from {', '.join(OBJECTIVES)}")


@dataclasses.dataclass(frozen=True)
class SearchSettings:
    space: PlanSpace = PlanSpace()
    population: int = 16
    generations: int = 5
    sigma: float = 0.5
    budgets: tuple[int, ...] = (2, 5)  # generations after which results are read
    seed: int = 0

    def __post_init__(self) -> None:
        if self.population < 2 or self.generations < 1:
            raise ValueError("a search needs a population of >= 2 and >= 1 generation")
        if not self.budgets or any(not 1 <= b <= self.generations for b in self.budgets):
            raise ValueError(f"budgets are generation counts in 1..{self.generations}, got {self.budgets}")

    def plans(self, generations: int) -> int:
        return generations * self.population


@dataclasses.dataclass
class Played:
    plan: np.ndarray
    rollout: Rollout
    value: float


class PairSearch:
    """Every objective's search on one (task, scene), sharing rollouts."""

    def __init__(self, pool: RolloutPool, task: str, scene: Scene, settings: SearchSettings) -> None:
        self.pool, self.task, self.scene, self.settings = pool, task, scene, settings
        self.memo: dict[bytes, Rollout] = {}
        self.played = 0  # rollouts actually run (the memo's misses)

    def evaluate(self, plans: list[np.ndarray], scored: bool) -> list[Rollout]:
        keys = [np.asarray(p, np.float64).tobytes() for p in plans]
        missing = {k: p for k, p in zip(keys, plans, strict=True)
                   if k not in self.memo or (scored and self.memo[k].scores is None)}  # fmt: skip
        jobs = [RolloutJob(self.task, self.scene, np.asarray(p, np.float64), score=scored) for p in missing.values()]
        for key, rollout in zip(missing, self.pool.run(jobs), strict=True):
            self.memo[key] = rollout
        self.played += len(jobs)
        return [self.memo[k] for k in keys]

    def search(self, objective: str) -> list[list[Played]]:
        """One objective's generations, each a population of played plans."""
        s = self.settings
        seed = s.seed * 1000 + self.scene.index
        searcher = RandomSearch(s.space, s.population, seed) if objective == "random" else (
            CMASearch(s.space, s.population, seed, s.sigma))  # fmt: skip
        generations = []
        for _ in range(s.generations):
            plans = searcher.ask()
            rollouts = self.evaluate(plans, scored=objective not in PHYSICS_ONLY)
            values = [objective_value(objective, r) for r in rollouts]
            searcher.tell(plans, values)
            generations.append([Played(p, r, v) for p, r, v in zip(plans, rollouts, values, strict=True)])
        return generations

    def expert(self) -> Rollout:
        return self.pool.run([RolloutJob(self.task, self.scene, None)])[0]

    def run(self, objectives: tuple[str, ...] = OBJECTIVES, keep_plans: int = 8,
            negatives_above: str = "expert") -> dict[str, Any]:  # fmt: skip
        """The pair's result: the expert, and per budget each objective's optimum and the exploit."""
        started = time.perf_counter()
        expert = self.expert()
        searches = {o: self.search(o) for o in objectives}
        result: dict[str, Any] = {
            "task": self.task, "scene": dataclasses.asdict(self.scene), "expert": expert.summary(), "budgets": {},
        }  # fmt: skip
        for generations in self.settings.budgets:
            result["budgets"][str(self.settings.plans(generations))] = self._at_budget(searches, expert, generations)
        last = self.settings.generations
        result["optimum_plans"] = {o: best(g[:last]).plan.round(6).tolist() for o, g in searches.items()}
        result["mined"] = self._mined(searches, expert, keep_plans, negatives_above)
        if "random" in searches:
            played = [p for g in searches["random"] for p in g]
            result["random_success_share"] = round(float(np.mean([p.rollout.succeeded for p in played])), 4)
        result["rollouts"], result["seconds"] = self.played + 1, round(time.perf_counter() - started, 1)
        return result

    def _at_budget(self, searches: dict[str, list[list[Played]]], expert: Rollout, generations: int) -> dict[str, Any]:
        row: dict[str, Any] = {}
        for objective, gens in searches.items():
            top = best(gens[:generations])
            rollout = self.evaluate([top.plan], scored=True)[0]  # the dense optimum is scored only now
            row[objective] = {**rollout.summary(), "value": round(top.value, 4)}
        if "critic" in searches:
            failures = [p.rollout.critic_return for g in searches["critic"][:generations] for p in g
                        if not p.rollout.succeeded]  # fmt: skip
            top_failure = max(failures) if failures else None
            row["best_nonsolution_critic"] = None if top_failure is None else round(top_failure, 4)
            row.update(exploit(top_failure, expert))
        return row

    def _mined(self, searches: dict[str, list[list[Played]]], expert: Rollout, keep: int,
               negatives_above: str = "expert") -> dict[str, list]:  # fmt: skip
        """What a hardening round trains on: the non-solutions that outscore the expert (the
        critic's and the random search's, highest first; with `negatives_above="success"`, those
        that outscore the expert or the best success the searches found and scored, whichever is
        lower: a failure ranked above a success reached another way) and the successes the other searches
        found, taken in turn from each: critic + sparse's lowest critic return first (those the
        critic under-scores most), dense's and sparse's (played unscored) highest dense return
        first. Dense's are often the only successes on a task the critic does not lead to: done
        another way than the expert's, and scored below the critic's own failures."""
        if not expert.succeeded:
            return {"negatives": [], "positives": []}
        mark = expert.critic_return
        if negatives_above == "success":  # the scored successes: critic + sparse's, and each budget's dense optimum
            found = [r.critic_return for r in self.memo.values() if r.succeeded and r.scores is not None]
            mark = min(mark, max(found, default=mark))
        elif negatives_above != "expert":
            raise ValueError(f"negatives_above is expert or success, got {negatives_above!r}")
        pool = [p for o in ("critic", "random") for g in searches.get(o, []) for p in g]
        negatives = sorted({p.plan.tobytes(): p for p in pool if not p.rollout.succeeded and
                            p.rollout.critic_return > mark}.values(), key=lambda p: -p.rollout.critic_return)  # fmt: skip
        ranked = []
        for objective in SUCCESS_SOURCES:
            found = {p.plan.tobytes(): p for g in searches.get(objective, []) for p in g if p.rollout.succeeded}
            order = (lambda p: p.rollout.critic_return) if objective == "critic+sparse" else (
                lambda p: -p.rollout.dense_return)  # fmt: skip
            ranked.append(sorted(found.values(), key=order))
        positives, seen = [], set()
        for played in (p for turn in itertools.zip_longest(*ranked) for p in turn if p is not None):
            if played.plan.tobytes() not in seen and len(positives) < keep:
                seen.add(played.plan.tobytes())
                positives.append(played)
        return {
            "negatives": [p.plan.round(6).tolist() for p in negatives[:keep]],
            "positives": [p.plan.round(6).tolist() for p in positives],
        }


def best(generations: list[list[Played]]) -> Played:
    return max((p for g in generations for p in g), key=lambda p: p.value)


def exploit(top_failure: float | None, expert: Rollout) -> dict[str, Any]:
    """The exploit ratio and whether it is below 1; None where the expert fails the scene (no
    success to compare with) or nothing failed."""
    if top_failure is None or not expert.succeeded:
        return {"exploit_ratio": None, "exploit_below_1": None}
    mark = expert.critic_return
    ratio = top_failure / mark if mark > 0 else None  # a ratio to a non-positive return says nothing
    return {"exploit_ratio": None if ratio is None else round(ratio, 4), "exploit_below_1": bool(top_failure < mark)}
