"""BenchMARL MAPPO on a swarm task, with ``swarm_envs.integrations.benchmarl.swarm_task``.

    python examples/integrations/benchmarl_mappo.py --frames 1200 [--pettingzoo]

A few collection/training iterations of ``--frames-per-batch`` frames (one frame is one
step of one world) over ``--n-envs`` worlds on CPU: batched (one ``SwarmTorchRLEnv`` of
``n_envs`` worlds) or, with ``--pettingzoo``, one PettingZoo env per world. Evaluation and
loggers are off (BenchMARL's run folder goes under ``--out``); prints the frames, the
seconds and the episode metrics BenchMARL logged last.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from typing import Any

from benchmarl.algorithms import MappoConfig
from benchmarl.environments.common import TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig

from swarm_envs.integrations.benchmarl import swarm_task


def make_experiment(task: TaskClass, frames: int, frames_per_batch: int, n_envs: int,
                    seed: int = 0, out: str | None = None, minibatch_iters: int = 2
                    ) -> Experiment:
    """A MAPPO ``Experiment`` on ``task`` with evaluation, rendering and loggers off."""
    config = ExperimentConfig.get_from_yaml()
    config.max_n_frames = frames
    config.on_policy_collected_frames_per_batch = frames_per_batch
    config.on_policy_n_envs_per_worker = n_envs
    config.on_policy_n_minibatch_iters = minibatch_iters
    config.on_policy_minibatch_size = min(400, frames_per_batch)
    config.evaluation = False
    config.render = False
    config.loggers = []
    config.create_json = False
    config.checkpoint_interval = 0
    config.save_folder = out or tempfile.mkdtemp(prefix="benchmarl_")
    return Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                      model_config=MlpConfig.get_from_yaml(),
                      critic_model_config=MlpConfig.get_from_yaml(), seed=seed,
                      config=config)


def run(experiment: Experiment) -> dict[str, Any]:
    """Run ``experiment``; its frames, wall and CPU seconds (``time.process_time``, steadier
    than wall time on a shared machine), and the last value of every key BenchMARL logged
    (collected even with no logger attached), summed collection seconds under
    ``collection_seconds``."""
    logged: dict[str, float] = {}
    collection = 0.0
    log = experiment.logger.log

    def record(values: dict, step: int | None = None) -> None:
        nonlocal collection
        logged.update(values)
        collection += values.get("timers/collection_time", 0.0)
        log(values, step=step)

    experiment.logger.log = record
    start, cpu = time.perf_counter(), time.process_time()
    experiment.run()
    return {"frames": float(experiment.total_frames), "seconds": time.perf_counter() - start,
            "cpu_seconds": time.process_time() - cpu, "collection_seconds": collection,
            "logged": logged}


def main(frames: int = 1200, frames_per_batch: int = 400, n_envs: int = 4,
         batched: bool = True, out: str | None = None, seed: int = 0) -> dict[str, Any]:
    task = swarm_task("headon", control="groups", batched=batched, n_robots=10,
                      max_cycles=100)
    return run(make_experiment(task, frames, frames_per_batch, n_envs, seed, out))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1200)
    parser.add_argument("--frames-per-batch", type=int, default=400)
    parser.add_argument("--n-envs", type=int, default=4)
    parser.add_argument("--pettingzoo", action="store_true",
                        help="one PettingZoo env per world instead of one batched env")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    out = main(args.frames, args.frames_per_batch, args.n_envs, not args.pettingzoo, args.out)
    prefix = "collection/episode_metrics/"
    episode = {k[len(prefix):]: round(v, 3) for k, v in out["logged"].items()
               if k.startswith(prefix)}
    print(f"{out['frames']:.0f} frames in {out['seconds']:.1f} s (collection "
          f"{out['collection_seconds']:.1f} s); episode metrics: {episode}")
