"""The stable-baselines3 face of ``swarm_envs``: a ``VecEnv`` with one slot per agent.

``SwarmVecEnv(scenario, control, n_worlds, seed, **env_kwargs)`` runs ``n_worlds``
independent worlds and exposes every robot (``control="robots"``) or every group
(``control="groups"``) of every world as one slot of a stable-baselines3 ``VecEnv``: one
policy is shared by all agents of that kind (parameter sharing). The worlds are one
batched simulation (``swarm_envs.batched.BatchedSwarmEnv``, with auto-reset), stepped by
one call whatever their number.

Slot layout
-----------
Slot ``w * A + k`` is agent ``k`` of world ``w`` (``robot_<k>`` or ``group_<k>``), where
``A = agents_per_world`` is the number of robots or groups of one world, so
``num_envs = n_worlds * A``. ``observation_space`` and ``action_space`` are the per-agent
``Box`` spaces of ``SwarmEnv``.

Episodes and auto-reset
-----------------------
All agents of a world end together (termination when every robot is at its goal,
truncation after ``max_cycles``). The step at which a world ends returns ``done=True``
for each of its slots, the observations of its next episode (the world is reset at
once), and in ``infos[i]`` for each of its slots:

- ``"terminal_observation"``: that slot's last observation of the finished episode;
- ``"TimeLimit.truncated"``: True when the world ended by ``max_cycles`` and not by
  termination (SB3 then bootstraps from the terminal observation);
- ``"episode_metrics"``: the episode's ``SwarmSim.summary()`` (one dict per world,
  shared by its slots; undefined values as ``None``, ``metrics.undefined_as_none``);
- ``"episode_seed"``: the seed of the finished episode, so that
  ``parallel_env(...).reset(seed=infos[i]["episode_seed"])`` replays it (up to the
  contact solver's order, see above).

Other steps return empty info dicts (one per slot; no per-step reward terms or metrics,
to keep the loop lean: use the PettingZoo env for those).

Seeding
-------
``seed(s)`` (called by SB3 with the algorithm's ``seed``) gives world ``w`` the seed
``s + w`` for the next ``reset()``; it fills SB3's per-slot ``_seeds`` list with the
world's seed in every slot of that world (``reset`` reads the first slot of each world).
Episode ``k`` of world ``w`` after that reset (``k = 0`` the first, then each
auto-reset, or ``reset()`` without a new seed) uses ``episode_seed(s + w, k)``:
``s + w`` itself for ``k = 0``, then a 63-bit seed derived with ``numpy.random.
SeedSequence([s + w, k])``. The run is thus deterministic given ``s``: two VecEnvs with
the same seed and actions give the same trajectories across auto-resets, and two PPO
runs with the same seed are identical. Without any seed, a world draws its base seed
from fresh OS entropy at its first reset.

The step path
-------------
The slots' actions go to the batched face's array step, the one under the PettingZoo
env's dict ``step``: the same simulation step, reward terms and observations, with no
dicts. ``tests/test_vector.py`` checks that rewards, observations and episode ends equal
those of the PettingZoo env for the same seed and actions (exactly in a lone world;
within pymunk's contact solver order in a batch, see ``swarm_envs.world``).

This module imports stable-baselines3 (and with it torch); ``import swarm_envs`` does not
import it.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvStepReturn,
)

from swarm_envs.batched import BatchedSwarmEnv, clip_unit_box, episode_seed
from swarm_envs.process_batch import ProcessBatch
from swarm_envs.sim import check_seed
from swarm_envs.validation import integer

__all__ = ["VECTOR_CONTROLS", "SwarmVecEnv", "episode_seed"]

#: The control modes a ``SwarmVecEnv`` supports (one agent kind, one pair of spaces).
VECTOR_CONTROLS: tuple[str, ...] = ("groups", "robots")


class SwarmVecEnv(VecEnv):
    """A stable-baselines3 ``VecEnv`` in which every robot or group of ``n_worlds``
    worlds is a slot (parameter sharing); see the module docstring for the slot layout,
    auto-reset, infos and seeding.

    Parameters
    ----------
    scenario : a scenario name of ``swarm_envs.SCENARIOS`` or a ``Scenario``.
    control : ``"groups"`` (the slots are the groups; the robots follow their ellipses
        with the paper's eq. (4)) or ``"robots"`` (the slots are the robots; the groups
        follow the scripted group controller).
    n_worlds : number of independent worlds (>= 1).
    seed : if given, ``seed(seed)`` is applied for the first ``reset()`` (world ``w``
        gets ``seed + w``).
    **env_kwargs : keyword arguments of ``BatchedSwarmEnv`` (``max_cycles``,
        ``reward_weights``, ``render_mode``, ``n_robots``, ...), the same for every world.

    Attributes
    ----------
    batch : the worlds, one ``BatchedSwarmEnv`` (its ``sim`` holds every world).
    agents_per_world : A, robots or groups per world.
    agent_names : the agent names of one world, in slot order.
    episode_seeds : (n_worlds,) seed of each world's current episode (None before reset).

    Examples
    --------
    >>> from swarm_envs.vector import SwarmVecEnv
    >>> venv = SwarmVecEnv("headon", "groups", n_worlds=4, seed=0, n_robots=20)
    >>> obs = venv.reset()                       # (8, 38) float32: 4 worlds x 2 groups
    >>> obs, rewards, dones, infos = venv.step(np.zeros((8, 2), np.float32))
    """

    def __init__(self, scenario: Any = "headon", control: str = "groups", n_worlds: int = 1,
                 seed: int | None = None, *, n_processes: int = 1,
                 start_method: str | None = None, **env_kwargs: Any) -> None:
        if not isinstance(control, str) or control not in VECTOR_CONTROLS:
            raise ValueError(f"SwarmVecEnv control must be one of {', '.join(VECTOR_CONTROLS)}"
                             f", got {control!r} (control='both' has two agent kinds with "
                             "different spaces; use the PettingZoo env for it)")
        if isinstance(n_worlds, (bool, np.bool_)) or not isinstance(
                n_worlds, (int, np.integer)) or n_worlds < 1:
            raise ValueError(f"n_worlds must be an integer >= 1, got {n_worlds!r}")
        if seed is not None:
            seed = check_seed(seed)
        n_processes = integer("n_processes", n_processes, low=1)
        self.n_processes = n_processes
        self.batch: BatchedSwarmEnv | ProcessBatch
        if n_processes == 1:
            if start_method is not None:
                raise ValueError("start_method needs n_processes > 1")
            self.batch = BatchedSwarmEnv(scenario, control, int(n_worlds), auto_reset=True,
                                         **env_kwargs)
        else:
            self.batch = ProcessBatch(scenario, control, int(n_worlds), n_processes,
                                      start_method=start_method, **env_kwargs)
        self.n_worlds = int(n_worlds)
        self.control = control
        self.kind = "robot" if control == "robots" else "group"
        self.agents_per_world = (self.batch.n_robots if control == "robots"
                                 else self.batch.n_groups)
        self.agent_names: list[str] = [f"{self.kind}_{k}" for k in range(self.agents_per_world)]
        super().__init__(self.n_worlds * self.agents_per_world,
                         self.batch.observation_spaces[control],
                         self.batch.action_spaces[control])
        self._act_dim = int(self.action_space.shape[0])
        self._actions: np.ndarray | None = None
        self.episode_seeds: list[int | None] = [None] * self.n_worlds
        self._has_reset = False
        if seed is not None:
            self.seed(seed)

    # ----------------------------------------------------------------- layout
    def slot(self, world: int, agent: int) -> int:
        """The slot index of agent ``agent`` of world ``world``."""
        return world * self.agents_per_world + agent

    def world_of(self, slot: int) -> int:
        """The world of slot ``slot``."""
        return slot // self.agents_per_world

    def _slot_indices(self, indices: VecEnvIndices) -> list[int]:
        idx = list(self._get_indices(indices))
        for i in idx:
            if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) \
                    or not 0 <= i < self.num_envs:
                raise IndexError(f"slot index {i!r} out of range for {self.num_envs} slots")
        return [int(i) for i in idx]

    # ---------------------------------------------------------------- seeding
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next ``reset()``: world ``w`` gets ``seed + w``.

        Parameters
        ----------
        seed : a non-negative integer, or None for a random one (drawn from numpy's
            global generator, as SB3 does, so ``set_random_seed`` makes it reproducible).

        Returns
        -------
        list
            The per-slot seeds (SB3's ``_seeds``): the world's seed in each of its slots.
        """
        if seed is None:
            # numpy's global generator, as SB3's VecEnv.seed: set_random_seed governs it
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max,  # noqa: NPY002
                                         dtype=np.uint32))
        seed = check_seed(seed)
        self._seeds = [seed + self.world_of(i) for i in range(self.num_envs)]
        return list(self._seeds)

    # ------------------------------------------------------------------ reset
    def reset(self) -> np.ndarray:
        """Reset every world; returns the (num_envs, D) float32 observations.

        A world with a pending seed (from ``seed``) starts its episode chain from it;
        one without continues its chain (or starts one from fresh entropy).
        """
        a = self.agents_per_world
        pending = [self._seeds[w * a] for w in range(self.n_worlds)]
        obs, info = self.batch.reset(seed=pending)
        seeds = info["episode_seed"].tolist()
        self.episode_seeds = list(seeds)
        for i in range(self.num_envs):
            self.reset_infos[i] = {"episode_seed": seeds[self.world_of(i)]}
        self._reset_seeds()
        self._reset_options()
        self._actions = None
        self._has_reset = True
        return obs.reshape(self.num_envs, -1)

    # ------------------------------------------------------------------- step
    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions of every slot, (num_envs, d) with d the action size (2;
        5 for groups with ``shape_control``); validated here, clipped to [-1, 1]."""
        if not self._has_reset:
            raise RuntimeError("SwarmVecEnv: call reset() before step()")
        arr = np.asarray(actions)
        expected = (self.num_envs, self._act_dim)
        if arr.dtype.kind not in "fiu":
            raise TypeError(f"actions must be a numeric array of shape {expected}, got dtype "
                            f"{arr.dtype}")
        if arr.shape != expected:
            raise ValueError(
                f"actions must have shape {expected} (one row per slot: {self.n_worlds} "
                f"world(s) x {self.agents_per_world} {self.kind}s), got {arr.shape}")
        arr = arr.astype(np.float64)
        finite = np.isfinite(arr)
        if not finite.all():
            i = int(np.flatnonzero(~finite.all(axis=1))[0])
            w, k = divmod(i, self.agents_per_world)
            raise ValueError(f"action of slot {i} (world {w}, {self.agent_names[k]}) is not "
                             f"finite: {arr[i].tolist()}")
        self._actions = clip_unit_box(arr)

    def step_wait(self) -> VecEnvStepReturn:
        """Step every world once with the stored actions; auto-reset the worlds that end.

        Returns
        -------
        obs : (num_envs, D) float32 (a finished world's slots hold its next episode's
            first observations).
        rewards : (num_envs,) float32.
        dones : (num_envs,) bool.
        infos : list of num_envs dicts (see the module docstring).
        """
        if self._actions is None:
            raise RuntimeError("SwarmVecEnv: step_wait() without step_async()")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, info = self.batch.step(
            {self.control: actions}, check=False)
        a = self.agents_per_world
        ended = info["ended"]
        dones = np.repeat(ended, a)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if ended.any():
            final = info["final_observation"]
            for w in np.flatnonzero(ended).tolist():
                summary = info["episode_metrics"][w]
                ended_seed = int(info["episode_seed"][w])
                by_time = bool(truncated[w])
                for k in range(a):
                    infos[w * a + k] = {"terminal_observation": final[w, k],
                                        "TimeLimit.truncated": by_time,
                                        "episode_metrics": summary,
                                        "episode_seed": ended_seed}
            self.episode_seeds = self.batch.episode_seeds.tolist()
        return obs.reshape(self.num_envs, -1), rewards.reshape(-1), dones, infos

    # ---------------------------------------------------------------- attributes
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of the worlds (``BatchedSwarmEnv``; with worker processes, the
        first worker's, whose settings are every worker's), one entry per slot."""
        value = (getattr(self.batch, attr_name) if self.n_processes == 1
                 else self.batch.get_attr(attr_name))
        return [value for _ in self._slot_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the worlds. They are one batched simulation, so the
        attribute is set for every slot: ``indices`` must name every slot (or be None).
        A settable attribute validates its value (``max_cycles`` takes integers >= 1)."""
        if len(set(self._slot_indices(indices))) != self.num_envs:
            raise ValueError(f"set_attr({attr_name!r}): the worlds are one simulation, so "
                             "an attribute is set for every slot (indices=None)")
        if self.n_processes > 1:
            self.batch.get_attr(attr_name)  # an AttributeError in a worker is raised here
            self.batch.set_attr(attr_name, value)
            return
        if not hasattr(self.batch, attr_name):
            raise AttributeError(f"the worlds have no attribute {attr_name!r}")
        setattr(self.batch, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a ``BatchedSwarmEnv`` method once (with worker processes: once in every
        worker, the first worker's result returned); returns its result for every slot
        of ``indices``."""
        slots = self._slot_indices(indices)
        if self.n_processes > 1:
            result = self.batch.call(method_name, *method_args, **method_kwargs)[0]
        else:
            result = getattr(self.batch, method_name)(*method_args, **method_kwargs)
        return [result for _ in slots]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None
                       ) -> list[bool]:
        """False for every slot: the worlds are a bare ``BatchedSwarmEnv``."""
        return [False] * len(self._slot_indices(indices))

    # ----------------------------------------------------------------- render
    def get_images(self) -> Sequence[np.ndarray | None]:
        """One RGB frame per slot: its world drawn by ``BatchedSwarmEnv.render`` (once
        per world; needs ``render_mode="rgb_array"``)."""
        frames = [self.batch.render(w) for w in range(self.n_worlds)]
        return [frames[self.world_of(i)] for i in range(self.num_envs)]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """The frame of world 0: an (H, W, 3) uint8 array in ``"rgb_array"`` mode, a
        window in ``"human"`` mode (returns None).

        The render mode is set at construction (``render_mode=...`` in ``env_kwargs``);
        ``mode``, if given, must equal it.
        """
        if self.render_mode is None:
            warnings.warn("SwarmVecEnv.render() called without a render_mode; pass "
                          "render_mode='rgb_array' or 'human' to SwarmVecEnv", stacklevel=2)
            return None
        if mode is not None and mode != self.render_mode:
            warnings.warn(f"SwarmVecEnv.render(mode={mode!r}) differs from the render_mode "
                          f"{self.render_mode!r} set at construction", stacklevel=2)
            return None
        return self.batch.render(0)

    def close(self) -> None:
        """Close the render window, if any, and stop the worker processes."""
        self.batch.close()

    def __repr__(self) -> str:
        return (f"SwarmVecEnv({self.batch.scenario.name!r}, control={self.control!r}, "
                f"n_worlds={self.n_worlds}, num_envs={self.num_envs})")
