"""stable-baselines3 PPO on ``swarm_envs.vector.SwarmVecEnv``: one shared policy over every
group of several worlds, the worlds stepped together in one batched simulation.

    python examples/integrations/sb3_swarmvec.py --steps 2048

Prints the agent-steps trained and the wall time.
"""

from __future__ import annotations

import argparse
import time

from stable_baselines3 import PPO

from swarm_envs.vector import SwarmVecEnv


def main(steps: int = 2048, seed: int = 0) -> dict[str, float]:
    # 4 worlds x 2 groups = 8 slots; SwarmVecEnv sets TimeLimit.truncated and auto-resets
    venv = SwarmVecEnv("headon", "groups", n_worlds=4, seed=seed, n_robots=10, max_cycles=64)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=128, n_epochs=2, seed=seed,
                device="cpu")
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    seconds = time.perf_counter() - start
    venv.close()
    return {"agent_steps": float(model.num_timesteps), "seconds": seconds}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2048)
    print(main(parser.parse_args().steps))
