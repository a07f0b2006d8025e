"""vlc-actor: SAC on one Meta-World task, rewarded by vlc-server over the bus (or not, to compare).

    vlc-actor --task drawer-open-v3 --reward vlc      # VLC + 50 x sparse success (the paper's)
    vlc-actor --task drawer-open-v3 --reward sparse   # 50 x success only
    vlc-actor --task drawer-open-v3 --reward dense    # Meta-World's hand-designed reward (reference)

Every --eval-every steps the deterministic policy runs --eval-episodes episodes on fixed
scenes; the success rate (success at any step, Meta-World's convention) goes to
OUT/metrics.jsonl with training episodes' returns. With --reward vlc the camera is rendered
exactly as the serving model was trained (its render spec comes from the server's status).
"""

from __future__ import annotations

import json
import os
import socket
import time

from vlc_client import entrypoint
from vlc_client.actor import checkpoint
from vlc_client.actor.metrics_log import MetricsLog
from vlc_client.actor.options import Args
from vlc_client.actor.task_env import TaskEnv, evaluation_seed

# torch, the simulator and the bus's client load in main(), after the arguments are parsed:
# --help and a bad argument answer in well under a second.


def main(args: Args) -> dict:
    import torch
    from safetensors.torch import save_file

    from vlc_client.actor.training import CriticLink, TrainingLoop, make_learner

    torch.set_num_threads(args.threads)
    warn_of_emulated_bf16(args)
    out = args.run_dir
    out.mkdir(parents=True, exist_ok=True)
    train = TaskEnv(args.task, args.seed, args.max_episode_steps)
    evaluation = TaskEnv(args.task, evaluation_seed(args.seed), args.max_episode_steps)
    agent, buffer = make_learner(args, train)
    saved = resumable(args)  # a checkpoint of other settings is refused before anything opens
    actor_id = args.actor_id or f"{args.task}-{args.seed}-{socket.gethostname()}-{os.getpid()}"
    critic = CriticLink.open(args, train, actor_id) if args.reward == "vlc" else None
    loop = TrainingLoop(args, train, agent, buffer, critic)
    if saved is not None:
        loop.restore(saved)
        checkpoint.truncate_metrics(out / "metrics.jsonl", saved.step)  # what it wrote after it, it writes again
        print(f"vlc-actor: resuming at step {saved.step} of {args.total_steps} from {out / checkpoint.FILE}",
              flush=True)  # fmt: skip
    metrics = MetricsLog(out / "metrics.jsonl", args.rerun, args.namespace, actor_id)
    try:
        loop.run(evaluation, metrics)
    finally:
        summary = loop.summary
        summary["profile"] = loop.profile()
        metrics.close()
        save_file(agent.state_dict(), str(out / "policy.safetensors"))
        (out / "policy.json").write_text(json.dumps({**summary, "args": checkpoint.settings_of(args)}, indent=2) + "\n")
        if critic is not None:
            critic.close()
    checkpoint.remove(out)  # the run ended: its policy is saved
    summary["critic_rewards"] = loop.critic_steps
    summary["wall_s"] = round(time.perf_counter() - loop.started, 1)
    lost = f"; critic lost {summary['critic_losses']}x" if summary["critic_losses"] else ""
    if summary["sparse_fallback_steps"]:
        lost += f", {summary['sparse_fallback_steps']} steps on sparse reward meanwhile"
    print(f"vlc-actor: {summary['steps']} steps, {summary['episodes']} episodes in {summary['wall_s']} s{lost}; "
          f"policy in {out}/policy.safetensors", flush=True)  # fmt: skip
    return summary


def warn_of_emulated_bf16(args: Args) -> None:
    from vlc_client.actor.sac_config import cpu_has_bf16_units

    if args.sac.bf16 and args.device == "cpu" and cpu_has_bf16_units() is False:
        print("vlc-actor: warning: --sac.bf16 on a CPU without bf16 units (no amx_bf16 or avx512_bf16 in "
              "/proc/cpuinfo): the update is emulated, many times slower than float32 (13x on an AMD EPYC; "
              "vlc-bench sac measures it here)", flush=True)  # fmt: skip


def resumable(args: Args) -> checkpoint.Checkpoint | None:
    """With --resume, the run directory's checkpoint (None: start afresh), once its settings are checked."""
    saved = checkpoint.Checkpoint.read(args.run_dir) if args.resume else None
    if saved is not None:
        saved.check(checkpoint.settings_of(args), args.run_dir, defaults=checkpoint.settings_of(Args()))
    elif args.resume:
        print(f"vlc-actor: --resume: no checkpoint in {args.run_dir}; starting afresh", flush=True)
    return saved


def cli() -> None:
    from vlc_client.reward_client import CriticError, NoServerError, RewardTimeout

    entrypoint.run(
        "vlc-actor", Args, main, __doc__, expected=(ValueError, NoServerError, RewardTimeout, CriticError),
        interrupted="interrupted (policy saved)", stop_on_sigterm=True,  # a supervisor's stop saves the policy too
    )  # fmt: skip


if __name__ == "__main__":
    cli()
