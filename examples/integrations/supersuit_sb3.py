"""stable-baselines3 PPO through SuperSuit's PettingZoo-to-VecEnv route, with the one fix
that route needs: SuperSuit's SB3 wrapper drops the truncation flags, so SB3 never sees
``TimeLimit.truncated`` and treats ``max_cycles`` as a real end (no bootstrap).
``TruncatedSB3VecEnv`` takes SuperSuit's gymnasium-style vector env and sets it; it also
takes SB3's ``seed()`` (which SuperSuit's wrapper forwards to a vector env without one:
``PPO(seed=...)`` fails).

    python examples/integrations/supersuit_sb3.py --steps 2048
    python examples/integrations/supersuit_sb3.py --steps 2048 --control both

``--control both`` (robots and groups acting, observations of 91 and 38 floats) pads the
observations to one size and appends a one-hot agent kind, so one policy serves both.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import supersuit as ss
from stable_baselines3 import PPO
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

import swarm_envs


class TruncatedSB3VecEnv(SB3VecEnvWrapper):
    """SuperSuit's SB3 wrapper, with ``infos[i]["TimeLimit.truncated"]`` set from the
    truncation flags (True when slot i ended by the time limit and not by termination)
    and ``seed(s)`` applied at the next ``reset()``, as SB3's own vector envs do."""

    _next_seed: int | None = None

    def seed(self, seed: int | None = None) -> list[int | None]:  # type: ignore[override]
        self._next_seed = seed
        return [seed] * self.num_envs

    def reset(self):  # type: ignore[override]
        seed, self._next_seed = self._next_seed, None
        obs, self.reset_infos = self.venv.reset(seed=seed)
        return obs

    def step_wait(self):  # type: ignore[override]
        obs, rewards, terms, truncs, infos = self.venv.step_wait()
        for info, term, trunc in zip(infos, terms, truncs, strict=True):
            info["TimeLimit.truncated"] = bool(trunc and not term)
        return obs, rewards, np.logical_or(terms, truncs), infos


def make_vec_env(control: str = "groups", n_copies: int = 2):
    env = swarm_envs.parallel_env("headon", control, n_robots=10, max_cycles=64)
    if control == "both":
        # one observation size and a kind flag (robot_* / group_*) for one shared policy;
        # the action spaces already agree (Box(-1, 1, (2,)) unless shape_control=True, which
        # then also needs ss.pad_action_space_v0)
        env = ss.pad_observations_v0(env)
        env = ss.agent_indicator_v0(env, type_only=True)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    # cloudpickles the env into each copy; num_cpus=0 keeps them in this process
    vec = ss.concat_vec_envs_v1(vec, n_copies, num_cpus=0, base_class="gymnasium")
    return TruncatedSB3VecEnv(vec)


def main(steps: int = 2048, seed: int = 0, control: str = "groups") -> dict[str, float]:
    venv = make_vec_env(control)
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
    parser.add_argument("--control", default="groups", choices=["robots", "groups", "both"])
    args = parser.parse_args()
    print(main(args.steps, control=args.control))
