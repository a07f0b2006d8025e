"""The options of every bench, torch-free: `vlc-bench --help` and `vlc-bench NAME --help` parse
them without loading torch or the simulator (each bench's code loads when it runs).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Annotated, Any, Literal

import tyro

from vlc_client.actor.sac_config import SACConfig
from vlc_client.render_spec import DEFAULT_SIZE
from vlc_client.reward_weights import W_VLC
from vlc_client.tasks import caption_of
from vlc_service import checkpoint_files as checkpoint
from vlc_service.checkpoint_files import default_checkpoint
from vlc_trainer.bench.loop_options import LoopBench
from vlc_trainer.bench.results import config_json
from vlc_trainer.bench.rl_protocol import RLProtocol
from vlc_trainer.bench.rl_speed_options import RLSpeedBench  # noqa: F401  (re-exported: vlc-bench's options)

Policy = Literal["random", "expert", "still", "sparse", "dense", "vlc", "vlc-loop"]  # vlc-bench probe's policies
UNTRAINED = ("random", "expert", "still")  # probe policies with no run behind them
REFERENCES = ("expert", "still")  # scripted references, left out of the probe's AUC


def checkpoint_captions(path: pathlib.Path) -> list[str]:
    """The training captions a checkpoint's config.json records."""
    try:
        return list(checkpoint.read_config(path).captions)
    except checkpoint.CheckpointError as err:
        raise ValueError(f"cannot read the checkpoint {path}: {err}") from None


@dataclasses.dataclass(frozen=True)
class WritesJson:
    """A bench whose results can also go to a JSON file (--json-out)."""

    json_out: pathlib.Path | None = None
    """Also write the results as JSON here."""


@dataclasses.dataclass(frozen=True)
class DatagenBench(WritesJson):
    """Measure vlc-datagen throughput and project the full MW50 recipe."""

    tasks: str = "reach-v3,drawer-open-v3,button-press-v3,door-open-v3,window-open-v3"
    """Tasks of the throughput workload."""
    successes: int = 2
    """Expert episodes per task in the throughput workload."""
    failures: int = 2
    """Noisy episodes per task in the throughput workload."""
    workers: tuple[int, ...] = (1, 2)
    """Worker counts to compare."""
    repeats: int = 3
    """Repeats of each measurement (the median is reported)."""
    resolution: int = DEFAULT_SIZE
    """Frame size of the workload."""
    msaa_off: bool = True
    """Also run the workload with the largest worker count and multisampling off (--multisample 0)."""
    project: bool = True
    """Also run the MW50 projection (one expert + one noisy episode per task, about 2 minutes)."""


@dataclasses.dataclass(frozen=True)
class TrainBench(WritesJson):
    """Measure training clips/s with the default CPU model."""

    captions_per_batch: int = 16
    """Captions (= matched successes) per batch."""
    failures_per_batch: int = 16
    """Failure clips per batch."""
    threads: tuple[int, ...] = (1, 2)
    """Torch thread counts to compare."""
    encoders: tuple[str, ...] = ("cnn", "efficientnet-lite0")
    """Image encoders to compare (a pretrained tower trains on cached features)."""
    text_encoder: Literal["minilm", "hashed"] = "minilm"
    """Caption encoder: minilm (the shipped models'; frozen, so its embeddings are cached and its cost is out of the step) or hashed (needs no MiniLM wheel, as on a GPU machine; as cheap in the step)."""
    steps: int = 10
    """Timed steps per repeat (after 2 warm-up steps)."""
    repeats: int = 3
    """Repeats (the median is reported)."""
    device: str = "cpu"
    """Torch device of the model and its optimizer (cuda on a GPU machine)."""


@dataclasses.dataclass(frozen=True)
class TowerBench(WritesJson):
    """Measure each image tower's frozen part per frame (what vlc-features and the server run) and the caption encoders per caption."""

    towers: tuple[str, ...] = ("efficientnet-lite0", "ViT-B-32")
    """Towers: efficientnet-lite0/-lite2 (their shipped weights) an open_clip architecture name (ViT-B-32, ViT-B-16, ...: built with random weights, saved to a temporary local directory and loaded through --model.clip-path, as a user's weights would be), or a local CLIP directory (your own weights)."""
    batch_sizes: tuple[int, ...] = (1, 12, 64)
    """Frames per call (1: one actor's step; 12: a window; 64: vlc-features' chunks)."""
    threads: tuple[int, ...] = (1, 2)
    """Torch thread counts to compare."""
    frame_size: int = DEFAULT_SIZE
    """Frames' side in pixels, as rendered (CLIP resizes them to its own input size)."""
    repeats: int = 5
    """Timed calls per case, after one warm-up (the median is reported)."""
    device: str = "cpu"
    """Torch device (cuda on a GPU machine)."""


@dataclasses.dataclass(frozen=True)
class ServeBench(WritesJson):
    """Measure vlc-server latency and throughput against in-process baselines."""

    checkpoint: pathlib.Path = checkpoint.default_checkpoint()
    """The model to serve (default: the shipped models/vlc-mw50)."""
    actors: tuple[int, ...] = (1, 4, 16)
    """Numbers of concurrent simulated actors."""
    steps: int = 200
    """Steps per actor per repeat."""
    repeats: int = 3
    """Repeats of each measurement (medians are reported)."""
    long_steps: int = 500
    """Length of the episode for the latency-vs-step-index check."""
    memory_episodes: int = 128
    """Live episodes opened for the memory-per-episode figure."""
    memory_steps: int = 100
    """Steps of each of those episodes."""
    threads: int = 1
    """Torch threads, for the server and the in-process baselines alike."""
    pipeline: int = 2
    """Observations in flight per actor in the pipelined runs (as vlc-actor --pipeline)."""
    batch_delay_ms: float = 2.0
    """The server's --batch-delay-ms."""
    actor_processes: int = 0
    """Run the simulated actors in this many processes of their own (0: threads of this process)."""
    rerun_modes: tuple[str, ...] = ("off", "save", "serve")
    """--rerun modes compared for the cost of the live view (empty: skip)."""
    rerun_actors: int = 16
    """Actors in the Rerun-cost runs."""
    rerun_only: bool = False
    """Run only the Rerun-cost comparison."""
    device: str = "cpu"
    """Torch device of the bench's server and of the in-process baselines (the peers run on the CPU)."""
    graph: Literal["eager", "trace", "compile"] = "trace"
    """How the tower runs, in our server, the in-process baselines and the peers alike (vlc-server --graph)."""
    bf16: bool = False
    """bf16 autocast in our server and the in-process baselines (vlc-server --bf16; for a GPU)."""
    peers: tuple[Literal["http", "ray"], ...] = ("http",)
    """Other reward servers measured beside ours with the same model and actors: http (FastAPI + uvicorn, OpenRLHF's serve_rm style: each step POSTs its window), ray (Ray Serve with @serve.batch); both from the trainer's `peers` extra (the dev lock has http's, not Ray); empty: none."""

    def __post_init__(self) -> None:
        if self.memory_episodes < 2 or self.memory_steps < 1:
            raise ValueError(f"--memory-episodes must be >= 2 and --memory-steps >= 1, got {self.memory_episodes}, "
                             f"{self.memory_steps}")  # fmt: skip
        if self.long_steps < 30:
            raise ValueError(f"--long-steps must be >= 30 (steps 5-15 against the last ones), got {self.long_steps}")
        import importlib.util

        for peer, modules in (("http", ("fastapi", "uvicorn")), ("ray", ("ray",))):
            missing = [m for m in modules if peer in self.peers and importlib.util.find_spec(m) is None]
            if missing:
                raise ValueError(f"--peers {peer} needs {', '.join(missing)}, the trainer's peers extra: "
                                 f'pip install -e "./trainer[peers]" (or --peers without {peer})')  # fmt: skip


@dataclasses.dataclass(frozen=True)
class ActorBench(WritesJson):
    """Measure actor env steps/s for sparse, vlc-blocking and vlc-pipelined rewards."""

    checkpoint: pathlib.Path = checkpoint.default_checkpoint()
    """The model the server serves (default: the shipped models/vlc-mw50)."""
    task: str = "drawer-open-v3"
    """Meta-World task."""
    steps: int = 400
    """Environment steps per run."""
    episode_steps: int = 200
    """Episode length."""
    pipeline: int = 8
    """Depth of the pipelined run."""
    vec_envs: tuple[int, ...] = ()
    """Also gymnasium.make_vec("vlc/TASK") with this many sub-envs each (e.g. 1 4 8; async, spawned), and the same without a reward (physics only)."""
    repeats: int = 3
    """Runs per mode (the median is reported)."""

    def __post_init__(self) -> None:
        if min(self.steps, self.episode_steps, self.pipeline, self.repeats, *self.vec_envs) < 1:
            raise ValueError("--steps, --episode-steps, --pipeline, --repeats and each of --vec-envs must be >= 1")


@dataclasses.dataclass(frozen=True)
class SACBench:
    """Milliseconds per SAC update: the plain form, the fused one, bf16, fewer updates, threads."""

    sac: Annotated[SACConfig, tyro.conf.OmitArgPrefixes] = SACConfig()
    """The SAC that is timed, vlc-actor's (--hidden, --batch-size, ...: the paper's 3 x 400, batch 256); each timed variant (bf16, update every 2 steps, threads) changes only its own field."""
    threads: tuple[int, ...] = (1, 2)
    """Torch thread counts (the fused float32 update is timed at each)."""
    widths: tuple[str, ...] = ()
    """Other networks to time the fused float32 update with, as WIDTHxDEPTH (e.g. 256x2 256x3: CleanRL's 2 x 256
    and one more), at the first thread count, beside --hidden."""
    updates: int = 20
    """Timed updates per variant per repeat (after 5 warm-up updates)."""
    repeats: int = 5
    """Repeats (the median is reported)."""
    out: str = ""
    """Also write the rows as JSON to this path."""

    def __post_init__(self) -> None:
        if not self.threads or min(self.threads) < 1:  # the SAC's own fields: SACConfig checks them
            raise ValueError("--threads needs at least one value, all >= 1")
        if min(self.updates, self.repeats) < 1:
            raise ValueError("--updates and --repeats must be >= 1")
        self.width_list()  # refuses a malformed --widths before anything runs

    def width_list(self) -> list[tuple[int, ...]]:
        """--widths as hidden-layer tuples: "256x2" -> (256, 256)."""
        out = []
        for spec in self.widths:
            width, _, depth = spec.partition("x")
            if not (width.isdigit() and depth.isdigit() and int(width) > 0 and int(depth) > 0):
                raise ValueError(f"--widths takes WIDTHxDEPTH, e.g. 256x2; got {spec!r}")
            out.append((int(width),) * int(depth))
        return out


def run_name(task: str, reward: str, seed: int) -> str:
    """The directory of one `vlc-bench rl` run inside its --out (read back by the probe and the reports)."""
    return f"{task}-{reward}-{seed}"


@dataclasses.dataclass(frozen=True)
class RLBench(RLProtocol):
    """Success-rate curves of SAC with VLC + sparse, sparse only and dense rewards."""

    tasks: tuple[str, ...] = ("reach-v3", "button-press-topdown-v3")
    """Meta-World tasks (easy ones: a CPU budget)."""
    rewards: tuple[Literal["vlc", "vlc-loop", "sparse", "dense"], ...] = ("vlc", "sparse", "dense")
    """Reward modes of vlc-actor; vlc-loop: VLC + sparse from a critic that learns from that run's own episodes (--loop.*)."""
    seeds: int = 3
    """Seeds per task and reward."""
    first_seed: int = 0
    """The first seed: runs seeds FIRST-SEED .. FIRST-SEED + SEEDS - 1 (adds seeds to an earlier comparison)."""
    parallel: int = 2
    """Runs at a time (one per core)."""
    pipeline: int = 4
    """--pipeline of the VLC runs."""
    camera_thread: bool = True
    """--camera-thread of the VLC runs: render on a thread of its own, overlapping the SAC update."""
    w_vlc: float = W_VLC
    """--w-vlc of the VLC runs: the weight of the scaled critic reward (the paper's 1)."""
    vlc_after_success: Literal["score", "hold"] = "score"
    """--vlc-after-success of the VLC runs: the critic's term after an episode's first success, its score (the paper's) or held there."""
    checkpoint: pathlib.Path = default_checkpoint()
    """The critic (default: the shipped models/vlc-mw50)."""
    out: pathlib.Path = pathlib.Path("runs/bench-rl")
    """Where runs, results.json and curves.png go."""
    report_only: bool = False
    """Run nothing: rebuild results.json, curves.png and the table from the runs already in --out."""
    resume: bool = True
    """Keep the runs in --out that reached --steps, go on with stopped ones from their last checkpoint (vlc-actor --resume; vlc-loop runs start over), and run the others."""
    sac: SACConfig = SACConfig()
    """SAC hyper-parameters of every run (vlc-actor's --sac.*)."""
    device: str = "cpu"
    """Torch device of every actor's SAC and of the server's critic (cuda on a GPU machine)."""
    held_out_tasks: tuple[str, ...] = ()
    """Tasks (of --tasks) whose VLC reward comes from --held-out-checkpoint, which must not have been trained on them."""
    held_out_checkpoint: pathlib.Path = default_checkpoint().with_name("vlc-mw40")
    """The critic for --held-out-tasks (default: the shipped models/vlc-mw40, MW10 held out)."""
    summary_out: pathlib.Path | None = None
    """Also write the summary table (per task and reward) as JSON here, e.g. docs/bench-rl.json."""
    record: pathlib.Path | None = None
    """Also copy each run's curve (metrics.jsonl) and its settings and profile (policy.json) here as it finishes, e.g. docs/rl-runs/NAME to commit: --resume and the report count a run recorded here as finished, so runs that span sessions lose nothing recorded when --out is gone (the probe still needs --out's policies)."""
    optimum: tuple[str, ...] = ()
    """Critics of --optimum-from (vlc-bench optimize's names, e.g. cascade-t10x5 sparse-t10x5) whose per-task figures at their largest budget go beside each task: does the critic's optimum succeed, does critic+sparse's, does sparse's (the planner's view of the same task)."""
    optimum_from: pathlib.Path = pathlib.Path("docs/bench-optimize.json")
    """vlc-bench optimize's summary file that --optimum reads."""
    loop: LoopBench = LoopBench()
    """The closed loop of the vlc-loop runs."""

    @property
    def seed_range(self) -> range:
        return range(self.first_seed, self.first_seed + self.seeds)

    def run_dir(self, task: str, reward: str, seed: int) -> pathlib.Path:
        return self.out / run_name(task, reward, seed)

    def recorded_dir(self, task: str, reward: str, seed: int) -> pathlib.Path | None:
        """Where --record keeps the run's curve and settings (None without --record)."""
        return None if self.record is None else self.record / run_name(task, reward, seed)

    def __post_init__(self) -> None:
        super().__post_init__()
        if "vlc-loop" in self.rewards and not self.loop.data and not self.report_only:
            raise ValueError("--rewards vlc-loop needs --loop.data: offline data rendered as the critic's frames")
        for task in self.tasks:
            caption_of(task)  # an unknown task: ValueError naming close matches
        if not self.tasks or not self.rewards:
            raise ValueError("--tasks and --rewards need at least one name each")
        if min(self.seeds, self.parallel) < 1 or self.first_seed < 0:
            raise ValueError("--seeds and --parallel must be >= 1, --first-seed >= 0")
        stray = sorted(set(self.held_out_tasks) - set(self.tasks))
        if stray:
            raise ValueError(f"--held-out-tasks {stray} are not among --tasks")
        if self.held_out_tasks and not self.report_only:
            trained_on = set(checkpoint_captions(self.held_out_checkpoint))
            seen = [t for t in self.held_out_tasks if caption_of(t) in trained_on]
            if seen:
                raise ValueError(f"{self.held_out_checkpoint} was trained on {seen}: they are not held out from it")

    def critic_of(self, task: str) -> tuple[pathlib.Path, str]:
        """The checkpoint that rewards `task` and the bus namespace of its server."""
        if task in self.held_out_tasks:
            return self.held_out_checkpoint, "bench-rl-held-out"
        return self.checkpoint, "bench-rl"


def rewarding_critic(settings: dict[str, Any], task: str) -> pathlib.Path:
    """The critic that rewarded `task` in a `vlc-bench rl` run of these settings (its results.json's
    config, not a checkpoint's config.json): the held-out one for a held-out task."""
    held_out = task in settings.get("held_out_tasks", ())
    return pathlib.Path(settings["held_out_checkpoint" if held_out else "checkpoint"])


PROBED_ALIKE = ("runs", "policies", "episodes", "stochastic", "critic")
"""What a probe's seeds kept by --resume must share with the seeds probed now."""


@dataclasses.dataclass(frozen=True)
class ProbeBench:
    """The critic's view of the RL policies' own episodes, beside the task's."""

    runs: pathlib.Path = pathlib.Path("runs/bench-rl")
    """A `vlc-bench rl --out` directory: its TASK-REWARD-SEED/policy.safetensors are replayed."""
    tasks: tuple[str, ...] = ("reach-v3",)
    """Tasks to probe."""
    policies: tuple[Policy, ...] = ("random", "sparse", "dense", "vlc")
    """Policies: the final policy of each reward mode's run, random (uniform actions), expert (Meta-World's scripted policy, going on after its success) and still (the expert until its first success, then a still arm, which holds some tasks' success the expert lets go)."""
    seed: int = 0
    """Which seed's runs to replay (the first, with --seeds)."""
    seeds: int = 1
    """How many seeds' runs from --seed on: each is probed on its own evaluation scenes, and the table adds the mean over seeds with a 95% interval."""
    episodes: int = 10
    """Episodes per policy: the evaluation scenes 0..N-1 that vlc-actor evaluates on."""
    stochastic: bool = False
    """Sample the policies' actions (what training visits) instead of their means (what evaluation runs)."""
    filmstrip_steps: tuple[int, ...] = (0, 25, 50, 100, 150, 200)
    """Steps of each policy's first episode shown in OUT-TASK-frames.png (empty: none)."""
    threads: int = 1
    """Torch CPU threads."""
    critic: pathlib.Path | None = None
    """Score with this checkpoint instead of the one that rewarded the runs (e.g. a vlc-loop run's last published, RUN/loop/published/round-N)."""
    out: pathlib.Path | None = None
    """Writes OUT.json and OUT.png; default RUNS/probe-seedS."""
    report_only: bool = False
    """Probe nothing: every summary, table and the figure again from OUT.json's episodes (the policies need not be there)."""
    resume: bool = False
    """Keep the seeds OUT.json already holds per task (probed with the same runs, policies, episodes, draws and critic) and probe only the others; OUT.json is written after each seed, so a stopped probe loses at most the seed it was on, and `--seed 3 --resume` adds seed 3 to seeds 0-2 (the table's mean over seeds covers all)."""

    def __post_init__(self) -> None:
        for task in self.tasks:
            caption_of(task)  # an unknown task: ValueError naming close matches
        if not self.tasks or not self.policies or self.episodes < 1 or self.seeds < 1:
            raise ValueError("--tasks and --policies need a name each; --episodes and --seeds must be >= 1")
        self.rl_config()  # no vlc-bench rl output there: a clear error now, not after loading models
        if self.report_only:
            if not self.out_stem.with_suffix(".json").is_file():
                raise ValueError(f"--report-only: no {self.out_stem.with_suffix('.json')} to report from")
            return
        probed = self.probed()
        missing = [
            str(self.run_dir(t, p, s)) for s in self.seed_range for t in self.tasks for p in self.policies
            if p not in UNTRAINED and s not in probed.get(t, {})
            and not (self.run_dir(t, p, s) / "policy.safetensors").is_file()
        ]  # fmt: skip
        if missing:
            raise ValueError(f"no policy.safetensors in {missing}: run vlc-bench rl --out {self.runs} first")

    @property
    def seed_range(self) -> range:
        return range(self.seed, self.seed + self.seeds)

    def run_dir(self, task: str, policy: str, seed: int) -> pathlib.Path:
        return self.runs / run_name(task, policy, seed)

    def rl_config(self) -> dict[str, Any]:
        """The settings of the `vlc-bench rl` run that made --runs (its results.json): the critics,
        which tasks were held out, the episode length. Read, not retyped, so the probe scores each
        task with the critic that rewarded it."""
        path = self.runs / "results.json"
        try:
            return json.loads(path.read_text())["config"]
        except (OSError, ValueError, KeyError) as err:
            raise ValueError(f"{path}: not a vlc-bench rl output ({err}); run vlc-bench rl --out {self.runs}") from None

    def critic_of(self, task: str) -> pathlib.Path:
        return self.critic if self.critic is not None else rewarding_critic(self.rl_config(), task)

    def held_out(self, task: str) -> bool:
        return task in self.rl_config()["held_out_tasks"]

    @property
    def out_stem(self) -> pathlib.Path:
        seeds = f"seed{self.seed}" if self.seeds == 1 else f"seeds{self.seed}-{self.seed_range[-1]}"
        return self.out or self.runs / f"probe-{seeds}"

    def previous(self) -> dict[str, Any] | None:
        """With --resume, OUT.json as an earlier probe left it (None without --resume or without the file);
        ValueError when it was probed otherwise than asked now."""
        path = self.out_stem.with_suffix(".json")
        if not self.resume or not path.is_file():
            return None
        try:
            results = json.loads(path.read_text())
            probed_with, tasks = results["config"], results["tasks"]  # the earlier probe's ProbeBench
        except (ValueError, KeyError, TypeError) as err:
            raise ValueError(f"--resume: {path} is not a vlc-bench probe output ({err})") from None
        asked = config_json(self)
        differ = [key for key in PROBED_ALIKE if probed_with.get(key) != asked[key]]
        if differ:
            raise ValueError(f"--resume: {path} was probed with other {', '.join(differ)} than asked now; "
                             "give another --out, or leave out --resume to probe every seed again")  # fmt: skip
        return {"config": probed_with, "tasks": tasks}

    def probed(self) -> dict[str, set[int]]:
        """Per task, the seeds --resume keeps from OUT.json (empty without --resume)."""
        previous = self.previous()
        return {task: {int(s) for s in probe["seeds"]} for task, probe in (previous or {"tasks": {}})["tasks"].items()}


@dataclasses.dataclass(frozen=True)
class SoakBench(WritesJson):
    """Soak a real vlc-server: N actor processes x S steps; losses, duplicates, order, latency, memory."""

    actors: int = 16
    """Actor processes."""
    steps: int = 1000
    """Observations per actor."""
    episode_steps: int = 100
    """Steps per episode."""
    in_flight: int = 4
    """Steps each actor may have awaiting their answer."""
    checkpoint: pathlib.Path = checkpoint.default_checkpoint()
    """The model the server runs (default: the shipped models/vlc-mw50)."""
    window_s: float = 10.0
    """Latency percentiles per window of this many seconds."""

    def __post_init__(self) -> None:
        if self.actors < 1 or self.steps < 1 or self.episode_steps < 1 or self.in_flight < 1:
            raise ValueError(f"soak sizes must be >= 1, got {self}")


@dataclasses.dataclass(frozen=True)
class HelpBench(WritesJson):
    """Seconds for each command's --help and for a bad argument, as a user runs them (min of repeats)."""

    commands: tuple[str, ...] = ("vlc-server", "vlc-router", "vlc-actor", "vlc-record", "vlc-datagen", "vlc-features",
                                 "vlc-train", "vlc-eval", "vlc-score", "vlc-bench")  # fmt: skip
    """Console scripts to time (from this environment's bin directory)."""
    repeats: int = 3
    """Runs of each (the minimum is reported: the machine's noise only adds)."""

    def __post_init__(self) -> None:
        if self.repeats < 1 or not self.commands:
            raise ValueError("--repeats must be >= 1 and --commands non-empty")
