"""BenchMARL MAPPO on a swarm task, with ``swarm_envs.integrations.benchmarl.swarm_task``.

    python examples/integrations/benchmarl_mappo.py --frames 1200

A few collection/training iterations of ``--frames-per-batch`` frames (one frame is one
step of one world) on CPU, no logging to disk beyond BenchMARL's run folder (written
under ``--out``).
"""

from __future__ import annotations

import argparse
import tempfile
import time

from benchmarl.algorithms import MappoConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig

from swarm_envs.integrations.benchmarl import swarm_task


def main(frames: int = 1200, frames_per_batch: int = 400, out: str | None = None,
         seed: int = 0) -> dict[str, float]:
    task = swarm_task("headon", control="groups", n_robots=10, max_cycles=100)
    config = ExperimentConfig.get_from_yaml()
    config.max_n_frames = frames
    config.on_policy_collected_frames_per_batch = frames_per_batch
    config.on_policy_n_envs_per_worker = 2
    config.on_policy_n_minibatch_iters = 2
    config.on_policy_minibatch_size = 200
    config.evaluation = False
    config.render = False
    config.loggers = []
    config.checkpoint_interval = 0
    config.save_folder = out or tempfile.mkdtemp(prefix="benchmarl_")
    experiment = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(),
                            critic_model_config=MlpConfig.get_from_yaml(),
                            seed=seed, config=config)
    start = time.perf_counter()
    experiment.run()
    return {"frames": float(experiment.total_frames), "seconds": time.perf_counter() - start}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1200)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    print(main(args.frames, out=args.out))
