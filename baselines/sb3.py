"""PPO (stable-baselines3) on ``swarm_envs`` with parameter sharing, and a trained
checkpoint as a policy.

- ``train_ppo(scenario, control, total_timesteps, seed, ...)`` trains one PPO policy
  shared by every group (``control="groups"``) or every robot (``control="robots"``) of
  ``n_worlds`` worlds (``swarm_envs.vector.SwarmVecEnv``), with observation and reward
  normalisation (``VecNormalize``) and episode statistics (``VecMonitor``).
- ``save(model, path)`` / ``load(path)``: a checkpoint is one SB3 zip file; the
  observation normalisation statistics and the task (scenario, control, env kwargs)
  travel inside it (the model attribute ``swarm_envs_meta``).
- ``SB3Policy(path_or_model)``: a checkpoint as a policy, batched ``act(obs)`` over the
  agents of one kind and ``__call__(observations_dict) -> actions_dict`` (the
  leaderboard's policy protocol).
- ``evaluate(policy, scenario, control, seeds, **env_kwargs)``: full episodes through the
  PettingZoo env; each episode's ``episode_metrics`` plus its summed reward.
- ``train_ppo(..., residual=ResidualSpec())``: residual PPO (``baselines.residual``), the
  network learns a correction added to the scripted controller's action; the spec travels
  in the checkpoint and ``SB3Policy`` composes the same action.

Security: an SB3 checkpoint holds pickled Python objects, and loading one runs code from
the file. ``load`` and ``SB3Policy`` open only the exact path the caller names (no
search paths, no ``.zip`` guessing, no downloads); load only checkpoints you trust.

PPO hyperparameters (``PPO_DEFAULTS``; override any with ``ppo_kwargs``)
-------------------------------------------------------------------------
==================  ===========  ===========  ==========================================
parameter           groups       robots       why
==================  ===========  ===========  ==========================================
n_worlds            64           32           128 / 640 slots (2 groups or 20 robots
                                              each): the batched sim's cost per world
                                              falls with the number of worlds
n_steps             128          64           16,384 / 40,960 samples per rollout
batch_size          2048         4096         8 / 10 minibatches per epoch: a large
                                              batch amortises torch's fixed cost per
                                              update (1 thread)
n_epochs            5            5            few passes over many samples
learning_rate       3e-4         3e-4         SB3 / PPO default
gamma               0.99         0.99         horizon ~100 steps = 5 s at dt 0.05: a
                                              swerve pays off within seconds
gae_lambda          0.95         0.95         default
clip_range          0.2          0.2          default
ent_coef            0.0          0.0          Gaussian policy; exploration from its std
vf_coef             0.5          0.5          default
max_grad_norm       0.5          0.5          default
net_arch            [64, 64]     [64, 64]     tanh MLP (SB3 default) on normalised obs
VecNormalize        obs+reward   obs+reward   positions are tens of metres, rewards
                                              ~0.05 per step: both need rescaling
==================  ===========  ===========  ==========================================

Rewards are the env's (``swarm_envs.rewards``): groups get their centre's progress, an
overlap penalty and the mean reward of their robots; robots their progress, contact,
stall and arrival terms.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

from baselines.residual import ResidualSpec, ResidualVecEnv, base_actions, base_policy, compose
from swarm_envs.env import parallel_env
from swarm_envs.vector import VECTOR_CONTROLS, SwarmVecEnv

__all__ = [
    "PPO_DEFAULTS",
    "RESIDUAL_POLICY_KWARGS",
    "SB3Policy",
    "evaluate",
    "load",
    "make_vec_env",
    "save",
    "train_ppo",
    "worker_cpu_seconds",
]

#: PPO hyperparameters per control mode (see the module docstring), plus ``n_worlds``.
PPO_DEFAULTS: dict[str, dict[str, Any]] = {
    "groups": {"n_worlds": 64, "n_steps": 128, "batch_size": 2048, "n_epochs": 5,
               "learning_rate": 3e-4, "gamma": 0.99, "gae_lambda": 0.95,
               "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5},
    "robots": {"n_worlds": 32, "n_steps": 64, "batch_size": 4096, "n_epochs": 5,
               "learning_rate": 3e-4, "gamma": 0.99, "gae_lambda": 0.95,
               "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5},
}

#: Default ``policy_kwargs`` of residual PPO: the network's initial action mean is near
#: zero (SB3's action layer gain 0.01) and its initial std exp(-1) = 0.37, so the first
#: rollouts stay near the scripted controller.
RESIDUAL_POLICY_KWARGS: dict[str, Any] = {"net_arch": [64, 64], "log_std_init": -1.0}

#: Name of the model attribute holding the task and the observation normalisation.
META_ATTR = "swarm_envs_meta"

_KIND = {"groups": "group", "robots": "robot"}


def _check_control(control: str) -> str:
    if control not in VECTOR_CONTROLS:
        raise ValueError(f"control must be one of {', '.join(VECTOR_CONTROLS)}, "
                         f"got {control!r}")
    return control


def make_vec_env(scenario: Any = "headon", control: str = "groups", n_worlds: int = 1,
                 seed: int | None = None, normalize: bool = True, gamma: float = 0.99,
                 residual: ResidualSpec | None = None, n_processes: int = 1,
                 **env_kwargs: Any) -> VecMonitor | VecNormalize:
    """The training VecEnv: ``SwarmVecEnv`` (in ``ResidualVecEnv`` if ``residual``), in
    ``VecMonitor`` (episode returns per slot), in ``VecNormalize`` (observations and
    rewards) if ``normalize``.

    Parameters
    ----------
    scenario, control, n_worlds, seed, n_processes, **env_kwargs : as ``SwarmVecEnv``.
    normalize : wrap in ``VecNormalize(norm_obs=True, norm_reward=True)``.
    gamma : discount of the reward normalisation (the algorithm's).
    residual : the actions are corrections to this scripted controller's.
    """
    venv: Any = SwarmVecEnv(scenario, _check_control(control), n_worlds, seed,
                            n_processes=n_processes, **env_kwargs)
    if residual is not None:
        venv = ResidualVecEnv(venv, residual, scenario, env_kwargs)
    venv = VecMonitor(venv)
    if normalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=gamma)
    return venv


def train_ppo(
    scenario: Any = "headon",
    control: str = "groups",
    total_timesteps: int = 100_000,
    seed: int = 0,
    n_worlds: int | None = None,
    policy_kwargs: dict[str, Any] | None = None,
    *,
    ppo_kwargs: Mapping[str, Any] | None = None,
    normalize: bool = True,
    verbose: int = 0,
    callback: Any = None,
    device: str = "cpu",
    torch_threads: int | None = 1,
    n_processes: int = 1,
    residual: ResidualSpec | None = None,
    **env_kwargs: Any,
) -> PPO:
    """Train PPO with one policy shared by every group or robot.

    Parameters
    ----------
    scenario : scenario name (or ``Scenario``).
    control : ``"groups"`` or ``"robots"``.
    total_timesteps : agent-steps (slot-steps) to train for; one world step of ``A``
        agents counts ``A``.
    seed : seeds PPO (torch, numpy, the action space) and the worlds (world ``w`` starts
        from ``seed + w``); the same seed gives the same weights.
    n_worlds : worlds run side by side (default ``PPO_DEFAULTS[control]["n_worlds"]``).
    policy_kwargs : SB3 ``policy_kwargs`` (default ``{"net_arch": [64, 64]}``, or
        ``RESIDUAL_POLICY_KWARGS`` with ``residual``).
    ppo_kwargs : overrides of ``PPO_DEFAULTS[control]`` (any ``PPO`` argument).
    normalize : observation and reward normalisation (``VecNormalize``).
    verbose, callback, device : as SB3's.
    torch_threads : if not None, ``torch.set_num_threads(torch_threads)`` (process-wide)
        before training. The networks are tiny, so one thread is fastest; on a shared
        2-core machine two threads were 7.8x slower (``examples/ppo_throughput.py``,
        docs/results/training.md).
    n_processes : worker processes the worlds are split over (``SwarmVecEnv``'s); the
        rollouts use that many cores while the learning stays in this process. Results
        are those of the same worlds in one process up to pymunk's contact solver order.
    residual : residual PPO: the network's action is added to this scripted
        controller's (``baselines.residual``); None is plain PPO.
    **env_kwargs : ``SwarmEnv`` keyword arguments (``n_robots``, ``max_cycles``, ...).

    Returns
    -------
    PPO
        The trained model; ``model.get_env()`` is its (normalising) VecEnv and
        ``model.swarm_envs_meta`` the task and normalisation statistics that ``save``
        stores with it.
    """
    control = _check_control(control)
    if torch_threads is not None:
        th.set_num_threads(int(torch_threads))
    kwargs = dict(PPO_DEFAULTS[control])
    kwargs.update(ppo_kwargs or {})
    worlds = int(kwargs.pop("n_worlds") if n_worlds is None else n_worlds)
    kwargs.pop("n_worlds", None)
    venv = make_vec_env(scenario, control, worlds, seed, normalize=normalize,
                        gamma=kwargs.get("gamma", 0.99), residual=residual,
                        n_processes=n_processes, **env_kwargs)
    if policy_kwargs is None:
        policy_kwargs = (dict(RESIDUAL_POLICY_KWARGS) if residual is not None
                         else {"net_arch": [64, 64]})
    model = PPO("MlpPolicy", venv, policy_kwargs=policy_kwargs, seed=seed, verbose=verbose,
                device=device, **kwargs)
    setattr(model, META_ATTR, {
        "scenario": scenario if isinstance(scenario, str) else getattr(scenario, "name", None),
        "control": control,
        "kind": _KIND[control],
        "n_worlds": worlds,
        "n_processes": int(n_processes),
        "seed": seed,
        "env_kwargs": dict(env_kwargs),
        "residual": None if residual is None else residual.to_dict(),
        "obs_norm": None,
    })
    model.learn(total_timesteps=int(total_timesteps), callback=callback)
    _refresh_meta(model)
    return model


def worker_cpu_seconds(model: PPO) -> float:
    """CPU seconds the worker processes of ``model``'s worlds have used (0.0 when the
    worlds live in this process): what ``time.process_time()`` of this process misses
    with ``n_processes > 1``."""
    venv = model.get_env()
    inner = venv.unwrapped if venv is not None else None
    if not isinstance(inner, SwarmVecEnv) or inner.n_processes == 1:
        return 0.0
    return float(sum(inner.batch.worker_cpu_seconds()))


def _refresh_meta(model: PPO) -> dict[str, Any]:
    """Copy the current observation normalisation of the model's env into its meta."""
    meta = getattr(model, META_ATTR, None)
    if meta is None:
        meta = {"scenario": None, "control": None, "kind": None, "env_kwargs": {},
                "obs_norm": None}
        setattr(model, META_ATTR, meta)
    vn = model.get_vec_normalize_env()
    if vn is not None and vn.norm_obs:
        meta["obs_norm"] = {"mean": vn.obs_rms.mean.tolist(), "var": vn.obs_rms.var.tolist(),
                            "epsilon": float(vn.epsilon), "clip_obs": float(vn.clip_obs)}
    return meta


def save(model: PPO, path: str | os.PathLike) -> Path:
    """Save ``model`` to exactly ``path`` (no suffix is added), with its task and
    observation normalisation statistics; returns the path."""
    path = Path(path)
    _refresh_meta(model)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        model.save(f)
    return path


def load(path: str | os.PathLike, device: str = "cpu") -> PPO:
    """Load a PPO checkpoint from exactly ``path``.

    Loading unpickles objects stored in the file, which can execute arbitrary code: load
    only files you trust. Only the path given is opened: no search paths, no ``.zip``
    suffix guessing, no downloads.

    Raises
    ------
    FileNotFoundError
        If ``path`` is not an existing file.
    """
    p = Path(path)
    if not p.is_file():
        what = "is a directory, not" if p.is_dir() else "does not exist; expected"
        raise FileNotFoundError(f"SB3 checkpoint {str(p)!r} {what} a checkpoint file (a .zip "
                                "written by baselines.sb3.save or PPO.save); only this exact "
                                "path is opened")
    with open(p, "rb") as f:
        return PPO.load(f, device=device)


class SB3Policy:
    """A trained PPO model as a policy for the agents of one kind.

    Parameters
    ----------
    path_or_model : a ``PPO`` model, or the path of a checkpoint (opened with ``load``:
        exactly that path; loading runs pickled code, so only load trusted files).
    deterministic : act with the mean of the Gaussian policy (True) or sample.
    kind : ``"group"`` or ``"robot"``, the agents it acts for; default from the
        checkpoint's task (``train_ppo``), else inferred from the agent names it is given.

    Notes
    -----
    Observations are normalised with the statistics saved with the model (from its
    ``VecNormalize``), as during training; actions are clipped to [-1, 1]. A residual
    checkpoint (``train_ppo(..., residual=...)``) acts with
    ``compose(a_base(obs), a_net, scale)``, the base controller bound to the checkpoint's
    task (``baselines.residual.base_policy``), as in training.
    """

    def __init__(self, path_or_model: PPO | str | os.PathLike, deterministic: bool = True,
                 kind: str | None = None) -> None:
        if isinstance(path_or_model, PPO):
            self.model = path_or_model
            meta = _refresh_meta(path_or_model)
        elif isinstance(path_or_model, (str, os.PathLike)):
            self.model = load(path_or_model)
            meta = getattr(self.model, META_ATTR, None) or {}
        else:
            raise TypeError(f"SB3Policy needs a PPO model or a checkpoint path, got "
                            f"{type(path_or_model).__name__}")
        if kind is not None and kind not in ("group", "robot"):
            raise ValueError(f"kind must be 'group' or 'robot', got {kind!r}")
        self.deterministic = bool(deterministic)
        self.kind: str | None = kind or meta.get("kind")
        self.meta = meta
        self.obs_dim = int(self.model.observation_space.shape[0])
        self.act_dim = int(self.model.action_space.shape[0])
        norm = meta.get("obs_norm")
        if norm is not None:
            self._mean = np.asarray(norm["mean"], np.float32)
            self._scale = 1.0 / np.sqrt(np.asarray(norm["var"], np.float32)
                                        + np.float32(norm["epsilon"]))
            self._clip = np.float32(norm["clip_obs"])
        else:
            self._mean = None
        spec = meta.get("residual")
        self.residual = None if spec is None else ResidualSpec.from_dict(spec)
        self.base = (None if self.residual is None else
                     base_policy(self.residual, meta["scenario"], meta["control"],
                                 meta.get("env_kwargs", {})))

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Observations as the network saw them in training."""
        if self._mean is None:
            return obs
        return np.clip((obs - self._mean) * self._scale, -self._clip, self._clip)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions for a batch of observations of this policy's kind.

        Parameters
        ----------
        obs : (n, D) (or (D,)) observations.

        Returns
        -------
        np.ndarray
            (n, d) (or (d,)) float32 actions in [-1, 1].
        """
        arr = np.asarray(obs, dtype=np.float32)
        single = arr.ndim == 1
        if single:
            arr = arr[None]
        if arr.ndim != 2 or arr.shape[1] != self.obs_dim:
            raise ValueError(f"observations must have shape (n, {self.obs_dim}) or "
                             f"({self.obs_dim},), got {np.shape(obs)}")
        if len(arr) == 0:
            return np.zeros((0, self.act_dim), np.float32)
        actions, _ = self.model.predict(self.normalize(arr), deterministic=self.deterministic)
        if self.residual is not None:
            actions = compose(base_actions(self.base, self.meta["control"], arr), actions,
                              self.residual.scale)
        actions = np.clip(np.asarray(actions, np.float32), -1.0, 1.0)
        return actions[0] if single else actions

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Actions for a PettingZoo observation dict (every agent must be of this
        policy's kind: ``robot_<i>`` or ``group_<j>``)."""
        names = list(observations)
        if not names:
            return {}
        kind = self.kind
        if kind is None:
            kinds = {a.split("_", 1)[0] for a in names}
            if len(kinds) != 1 or not kinds <= {"robot", "group"}:
                raise ValueError("SB3Policy without a kind needs agents of one kind "
                                 f"(robot_<i> or group_<j>), got {sorted(kinds)}")
            kind = kinds.pop()
        prefix = f"{kind}_"
        foreign = [a for a in names if not a.startswith(prefix)]
        if foreign:
            raise ValueError(f"SB3Policy acts for {kind} agents only; got {foreign[:3]} "
                             "(combine it with a policy for the other kind)")
        actions = self.act(np.stack([observations[a] for a in names]))
        return dict(zip(names, actions, strict=True))


def evaluate(policy: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]],
             scenario: Any = "headon", control: str = "groups",
             seeds: Iterable[int] = (0,), **env_kwargs: Any) -> list[dict[str, Any]]:
    """Play one full episode per seed through the PettingZoo env.

    Parameters
    ----------
    policy : maps the observation dict to the action dict (an ``SB3Policy`` or any
        callable with the leaderboard's protocol).
    scenario, control, **env_kwargs : the env (``swarm_envs.parallel_env``).
    seeds : one episode per seed (``env.reset(seed=s)``); a policy with a ``reset``
        method (the scripted ones) gets ``policy.reset(seed=s)`` before each episode.

    Returns
    -------
    list of dict
        Per episode: its ``episode_metrics`` (``SwarmSim.summary()``), plus ``seed``,
        ``reward`` (summed over agents and steps), ``reward_per_agent``, ``terminated``
        and ``truncated``.
    """
    env = parallel_env(scenario, control, **env_kwargs)
    records = []
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=int(seed))
            reset = getattr(policy, "reset", None)
            if callable(reset):
                reset(seed=int(seed))
            total = 0.0
            terminations: dict[str, bool] = {}
            truncations: dict[str, bool] = {}
            infos: dict[str, dict] = {}
            while env.agents:
                obs, rewards, terminations, truncations, infos = env.step(policy(obs))
                total += float(sum(rewards.values()))
            metrics = next(iter(infos.values()))["episode_metrics"]
            records.append({"seed": int(seed), **metrics, "reward": total,
                            "reward_per_agent": total / len(env.possible_agents),
                            "terminated": any(terminations.values()),
                            "truncated": any(truncations.values())})
    finally:
        env.close()
    return records
