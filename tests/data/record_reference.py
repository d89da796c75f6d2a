"""Record the reference trajectories of tests/test_reference.py.

The file ``reference_trajectories.npz`` beside this script was first written by it at
commit 47c1895, before the speed work of issue 5, so that optimisations of the step can
be checked against the behaviour they must keep; it was re-recorded when the scenarios'
groups began to wait for their robots outside under sliding contacts
(``GroupGains.catch_up`` 0.8): of its arrays only the flat baseline's run on headon (its
ellipses, metrics and summary) and the robots' observations of ``env_robots_headon``
moved by more than 1e-7. Regenerate it only when a change of
behaviour is intended (and say so in the commit): ``python tests/data/record_reference.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: name -> (scenario, scenario kwargs, sim kwargs, steps, every)
SIM_CASES: dict[str, tuple[str, dict, dict, int, int]] = {
    # recorded at a 24 m distance (the default grows with N)
    "headon_stall_unicycle_hier": ("headon", {"n_robots": 100, "distance": 24.0}, {}, 200, 20),
    "headon_stall_unicycle_flat": ("headon", {"n_robots": 100, "distance": 24.0},
                                   {"robot_controller": "flat"}, 200, 20),
    "crossing_slide_holonomic": ("crossing", {"n_robots": 40, "n_groups": 8,
                                              "contact": "slide", "robot_model": "holonomic"},
                                 {}, 200, 20),
    "crossing_stall_straight": ("crossing", {"n_robots": 40, "n_groups": 4},
                                {"group_controller": "straight"}, 150, 15),
    "epuck_kinematic": ("epuck", {}, {}, 200, 20),
    "shared_goal": ("shared_goal", {}, {}, 150, 15),
    "bottleneck": ("bottleneck", {}, {}, 150, 15),
    "scale_slide_holonomic": ("scale", {"n_robots": 1000, "n_groups": 8, "contact": "slide",
                                        "robot_model": "holonomic"}, {}, 60, 20),
}
#: name -> (scenario, scenario kwargs, env kwargs, steps)
ENV_CASES: dict[str, tuple[str, dict, dict, int]] = {
    "env_robots_headon": ("headon", {"n_robots": 48}, {"control": "robots"}, 40),
    "env_groups_crossing": ("crossing", {"n_robots": 40, "n_groups": 4}, {"control": "groups"},
                            40),
    "env_both_shared_goal": ("shared_goal", {}, {"control": "both"}, 40),
}
SEED = 3
#: The summary keys the references hold (metrics added later have tests of their own).
RECORDED_SUMMARY_KEYS: tuple[str, ...] = (
    "steps", "paper_time", "censored", "n_not_passed", "makespan", "makespan_censored",
    "n_arrived", "mean_arrival_time", "success_rate", "throughput", "collisions",
    "intergroup_collisions", "collisions_per_robot_minute", "min_clearance", "cohesion",
    "overlap_integral", "stall_fraction", "blocked_fraction", "smoothness")
PATH = Path(__file__).with_name("reference_trajectories.npz")


#: The metrics the reference holds: those of the step and the summary when it was
#: recorded. Metrics added since are not in it, and the comparison leaves them out.
RECORDED_STEP_KEYS = ("arrivals", "at_goal_fraction", "blocked_fraction", "cohesion",
                      "contacts", "contacts_begun", "intergroup_contacts_begun",
                      "mean_accel", "min_clearance", "overlap_area", "passed_fraction",
                      "stall_fraction")


def sim_trajectory(case: str) -> dict[str, np.ndarray]:
    from swarm_envs.sim import SwarmSim

    name, kwargs, sim_kwargs, steps, every = SIM_CASES[case]
    sim = SwarmSim(name, **sim_kwargs, **kwargs)
    sim.reset(SEED)
    pos, ell, met = [], [], []
    for t in range(1, steps + 1):
        out = sim.step()
        if t % every == 0:
            pos.append(np.array(sim.positions))
            ell.append(np.array(sim.ellipses))
            met.append([out.metrics[k] for k in RECORDED_STEP_KEYS])
    summary = sim.summary()
    keys = sorted(k for k in RECORDED_SUMMARY_KEYS if isinstance(summary[k], float | int))
    return {"positions": np.stack(pos), "ellipses": np.stack(ell),
            "metrics": np.array(met, dtype=float),
            "summary": np.array([summary[k] for k in keys], dtype=float)}


def env_trajectory(case: str) -> dict[str, np.ndarray]:
    from swarm_envs import parallel_env

    name, kwargs, env_kwargs, steps = ENV_CASES[case]
    env = parallel_env(name, **env_kwargs, **kwargs)
    obs, _ = env.reset(seed=SEED)
    rng = np.random.default_rng(SEED)
    agents = list(env.possible_agents)
    observations, rewards = [], []
    for _ in range(steps):
        actions = {a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32)
                   for a in env.agents}
        obs, rew, _, _, _ = env.step(actions)
        observations.append(np.concatenate([obs[a] for a in agents]))
        rewards.append([rew[a] for a in agents])
        if not env.agents:
            break
    return {"observations": np.stack(observations), "rewards": np.array(rewards, dtype=float)}


def main() -> None:
    arrays = {}
    for case in SIM_CASES:
        for key, value in sim_trajectory(case).items():
            arrays[f"{case}/{key}"] = value
    for case in ENV_CASES:
        for key, value in env_trajectory(case).items():
            arrays[f"{case}/{key}"] = value
    np.savez_compressed(PATH, **arrays)
    print(f"wrote {PATH} ({PATH.stat().st_size / 1e3:.0f} kB, {len(arrays)} arrays)")


if __name__ == "__main__":
    main()
