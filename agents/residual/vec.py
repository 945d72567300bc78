"""Residual envs as a stable-baselines3 ``VecEnv`` on the batched physics: :func:`make_vec_env`.

``make_vec_env(env_id, n_envs, base="blf_dsc", batched=True)`` runs ``n_envs`` residual envs
(:class:`agents.residual.wrapper.ResidualWrapper`: ``u = clip(u_base + scale * a, -1, 1)``, the
residual held over ``n_hold`` env steps) as one :class:`ResidualVecEnv`: every env step of a hold
is one call of the ehagym vector env (``gymnasium.make_vec(env_id, vectorization_mode=
"vector_entry_point")``, one physics call for all envs) and one batched call of the base
controller (:meth:`agents.base.MultiActuatorController.predict_rows`). ``batched=False`` builds the
same envs as a ``DummyVecEnv`` of single ``ResidualWrapper`` envs, one after the other; both give
the same transitions bit for bit (observations, rewards, dones, infos; ``tests/test_residual_vec.py``).

SB3's ``VecEnv`` contract: an env whose episode ended is reset in the same ``step_wait``; its
last observation is ``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]`` is
``truncated and not terminated``; rewards are float32 (as ``DummyVecEnv`` stores them).

An env that ends part-way through a hold (termination at an env step that is not the hold's last)
sits out the rest of the hold: the vector env keeps stepping every sub-env, so that sub-env is put
back to the start of its ended episode (a replay of its record, which draws nothing from its
generator) and stepped with the valve closed, its results discarded; it is reset to its next
episode at the end of the hold, as a single env is reset by ``DummyVecEnv``.

Episode seeds: with ``seeds`` (a sequence or range), env ``i`` draws each episode's seed from
``seeds`` with a :class:`agents.residual.wrapper.SeedSchedule` started at ``seed + i`` (cyclic
with ``cycle``); without, env ``i``'s first episode is seeded ``seed + i`` and later ones continue
its generator. ``VecEnv.seed(s)`` restarts both at the next ``reset()`` as for ``DummyVecEnv``.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from agents.residual.wrapper import (
    ResidualSettings,
    ResidualWrapper,
    SeedSchedule,
    hold_steps,
    make_base,
    n_features,
)
from ehagym.envs import layout

# ``ResidualVecEnv`` (the class) is built on first access, so importing this module imports no SB3
__all__ = ["BASES", "ResidualBatchCore", "make_vec_env", "unbatch_info", "unbatch_rows"]

#: Base controllers of :func:`make_vec_env` (any name of :data:`agents.base.CONTROLLERS` works).
BASES = (None, "pi", "qlf_dob", "blf_dsc")

_I = {name: layout.NAMES.index(name) for name in layout.NAMES}


def unbatch_info(info: dict[str, Any], i: int) -> dict[str, Any]:
    """Row ``i`` of a batched info dict of the ehagym vector env, as the single env gives it.

    Nested dicts are unbatched too; 1-D rows become Python scalars, other rows are copied;
    Gymnasium's ``_key`` masks are dropped.
    """
    return unbatch_rows(info, np.array([i]))[0]


def _column_rows(info: dict[str, Any], idx: NDArray[np.intp]) -> list[dict[str, Any]]:
    keys: list[str] = []
    cols: list[list[Any]] = []
    for k, v in info.items():
        if k.startswith("_"):
            continue
        keys.append(k)
        if type(v) is dict:
            cols.append(_column_rows(v, idx))
        elif type(v) is np.ndarray and v.ndim == 1 and v.dtype != object:
            cols.append(v[idx].tolist())  # Python scalars, as the single env's unbatched info
        elif type(v) is np.ndarray and v.dtype == object:
            cols.append([copy.deepcopy(x) for x in v[idx]])
        else:
            cols.append(list(v[idx]))  # rows of a fresh copy
    return [dict(zip(keys, vals, strict=True)) for vals in zip(*cols, strict=True)]


def unbatch_rows(info: dict[str, Any], idx: NDArray[np.intp]) -> list[dict[str, Any]]:
    """Rows ``idx`` of a batched info dict (see :func:`unbatch_info`), one dict per row."""
    return _column_rows(info, np.asarray(idx, dtype=np.intp))


class ResidualBatchCore:
    """The residual mechanics of :class:`agents.residual.wrapper.ResidualCore` over ``N`` envs (rows).

    The same float arithmetic, row by row, as the single-env core (what makes the batched and the
    ``DummyVecEnv`` transitions equal bit for bit). :class:`ResidualVecEnv` drives all ``N`` rows
    at once; the harness controller (:class:`agents.residual.controller.ResidualController`) drives
    any subset of rows per call (``envs``), its episodes running side by side, and grows the rows
    with the batch (:meth:`grow`).
    """

    def __init__(self, n: int, n_actuators: int, settings: ResidualSettings, base: Any) -> None:
        self.N, self.n_actuators, self.settings, self.base = 0, n_actuators, settings, base
        self.scale = np.float32(settings.scale)
        na = n_actuators
        self.a = np.zeros((0, na), np.float32)
        self.a_prev = np.zeros((0, na), np.float32)
        self.u_base = np.zeros((0, na), np.float32)
        self._e_sum = np.zeros((0, na))
        self._e_n = np.zeros(0, np.int64)
        self._e_hold = np.zeros((0, na))
        self.n_nonfinite = np.zeros(0, np.int64)
        self._e_cols = np.arange(n_actuators) * layout.N_FIELDS + _I["e"]
        self.grow(n)

    def grow(self, n: int) -> None:
        """At least ``n`` rows (new rows start as :meth:`reset` leaves them)."""
        extra = n - self.N
        if extra <= 0:
            return
        na = self.n_actuators
        self.a = np.concatenate([self.a, np.zeros((extra, na), np.float32)])
        self.a_prev = np.concatenate([self.a_prev, np.zeros((extra, na), np.float32)])
        self.u_base = np.concatenate([self.u_base, np.zeros((extra, na), np.float32)])
        self._e_sum = np.concatenate([self._e_sum, np.zeros((extra, na))])
        self._e_n = np.concatenate([self._e_n, np.zeros(extra, np.int64)])
        self._e_hold = np.concatenate([self._e_hold, np.zeros((extra, na))])
        self.n_nonfinite = np.concatenate([self.n_nonfinite, np.zeros(extra, np.int64)])
        self.N = n
        self._all = np.arange(n, dtype=np.int64)

    def reset(self, envs: NDArray[np.intp]) -> None:
        """Start of an episode in the rows ``envs``: zero residual, error sums and counts."""
        self.a[envs] = 0.0
        self.a_prev[envs] = 0.0
        self.u_base[envs] = 0.0
        self._e_sum[envs] = 0.0
        self._e_n[envs] = 0
        self._e_hold[envs] = 0.0
        self.n_nonfinite[envs] = 0

    def observe(self, obs: NDArray, envs: NDArray[np.intp], start: bool | NDArray[np.bool_] = False) -> None:
        """Env observations ``obs`` of ``envs`` (rows): advance their base controllers.

        ``start`` (one flag, or one per row) marks a row's first observation of an episode: its
        base controller starts from its initial state.
        """
        if self.base is not None and len(envs):
            if isinstance(start, np.ndarray):
                starts = start
            else:
                starts = np.ones(len(envs), bool) if start else None
            self.u_base[envs] = self.base.predict_rows(obs, envs, starts)
        per = np.asarray(obs, dtype=np.float64).reshape(len(envs), self.n_actuators, layout.N_FIELDS)
        self._e_sum[envs] += per[:, :, _I["e"]]
        self._e_n[envs] += 1

    def observe_all(self, obs: NDArray) -> None:
        """Env observations of every env (rows in env order): advance every base controller."""
        if self.base is not None:
            self.u_base = self.base.predict_rows(obs, self._all)
        self._e_sum += obs[:, self._e_cols]
        self._e_n += 1

    def residual(self, envs: NDArray[np.intp] | None = None) -> NDArray[np.float32]:
        """``scale * a`` of the current decision (normalized), of every row or of the rows ``envs``."""
        return (self.scale * (self.a if envs is None else self.a[envs])).astype(np.float32)

    def applied(self, res: NDArray[np.float32], out: NDArray[np.float32],
                envs: NDArray[np.intp] | None = None) -> NDArray[np.float32]:
        """The applied command ``clip(u_base + res, -1, 1)`` (``clip(res)`` without a base), into ``out``.

        ``res`` and ``out`` are of every row, or of the rows ``envs``.
        """
        if self.base is None:
            return np.clip(res, -1.0, 1.0, out=out)
        np.add(self.u_base if envs is None else self.u_base[envs], res, out=out)
        return np.clip(out, -1.0, 1.0, out=out)

    def decide(self, a: NDArray, envs: NDArray[np.intp] | None = None) -> NDArray[np.bool_]:
        """New residual actions of every row or of the rows ``envs``; return which rows were finite.

        A row with a non-finite entry becomes zero (the base command is applied for its hold) and
        is counted in :attr:`n_nonfinite`.
        """
        rows = self._all if envs is None else np.asarray(envs, dtype=np.int64)
        a = np.asarray(a, dtype=np.float32).reshape(len(rows), self.n_actuators)
        finite = np.isfinite(a).all(axis=1)
        if not finite.all():
            a = np.where(finite[:, None], a, np.float32(0.0))
            self.n_nonfinite[rows] += ~finite
        a = np.clip(a, -1.0, 1.0).astype(np.float32)
        if envs is None:
            self.a_prev, self.a = self.a, a
        else:
            self.a_prev[rows] = self.a[rows]
            self.a[rows] = a
        # mean error over the hold that just ended (the last decision's period)
        have = rows[self._e_n[rows] > 0]
        self._e_hold[have] = self._e_sum[have] / self._e_n[have, None]
        self._e_sum[rows] = 0.0
        self._e_n[rows] = 0
        return finite

    def features(self, obs: NDArray, envs: NDArray[np.intp]) -> NDArray[np.float32]:
        """Residual observations ``(len(envs), n_features)`` for the env observations of the rows ``envs``."""
        per = np.asarray(obs, dtype=np.float64).reshape(len(envs), self.n_actuators, layout.N_FIELDS)
        sc = layout.SCALE
        e = per[..., _I["e"]] * sc[_I["e"]]
        edot = per[..., _I["ydot"]] * sc[_I["ydot"]] - per[..., _I["yd_1"]] * sc[_I["yd_1"]]
        cols = [
            e * 1e3,
            self._e_hold[envs] * sc[_I["e"]] * 1e3,
            edot * 1e2,
            per[..., _I["y_d"]],
            per[..., _I["yd_1"]],
            per[..., _I["yd_2"]],
            per[..., _I["yd_3"]],
            self.u_base[envs].astype(np.float64) * 10.0,
            self.a[envs].astype(np.float64),
        ]
        if self.settings.include_pressures:
            cols += [per[..., _I["p_a"]], per[..., _I["p_b"]]]
        return np.stack(cols, axis=-1).reshape(len(envs), -1).astype(np.float32)


def _vec_env_base() -> type:
    from stable_baselines3.common.vec_env import VecEnv

    return VecEnv


def _make_class() -> type:
    VecEnv = _vec_env_base()

    class ResidualVecEnv(VecEnv):
        """``n_envs`` residual envs on one ehagym vector env (see the module docstring).

        Parameters
        ----------
        env_id : str
            An ehagym env id with a ``vector_entry_point``.
        n_envs : int
            Number of envs.
        settings : ResidualSettings
            Residual settings (``settings.base`` is the base controller, None for pure RL).
        seed : int
            Seed of the first episodes (or of the seed schedules).
        env_kwargs : dict or None
            Arguments of the env (as for ``gymnasium.make``).
        seeds : sequence of int or range or None
            Episode seeds to draw from (None: each env's own generator).
        cycle : bool
            Go through ``seeds`` in order.
        """

        def __init__(self, env_id: str, n_envs: int, settings: ResidualSettings, seed: int = 0,
                     env_kwargs: dict[str, Any] | None = None, seeds: Sequence[int] | range | None = None,
                     cycle: bool = False) -> None:
            import ehagym  # noqa: F401 - registers the ids

            self.vec = gym.make_vec(env_id, num_envs=int(n_envs), vectorization_mode="vector_entry_point",
                                    **dict(env_kwargs or {}))
            self.settings = settings
            u = self.vec.unwrapped
            self.n_actuators = n = int(u.n_actuators)
            self.dt = float(u.dt)
            self.n_hold = hold_steps(settings.policy_period, self.dt)
            self.base = base = make_base(settings, self.vec)
            self.render_mode = None
            obs_space = spaces.Box(-np.inf, np.inf, (n_features(n, settings.include_pressures),), np.float32)
            act_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
            super().__init__(int(n_envs), obs_space, act_space)
            self.core = ResidualBatchCore(self.num_envs, n, settings, base)
            self.schedules = (None if seeds is None else
                              [SeedSchedule(seeds, seed + i, cycle) for i in range(self.num_envs)])
            self.seed(seed)
            self._records: list[Any] = [None] * self.num_envs
            self._all = np.arange(self.num_envs, dtype=np.int64)
            self._obs: NDArray | None = None
            self._feats: NDArray[np.float32] | None = None
            self._actions: NDArray | None = None
            max_steps = int(getattr(u, "max_steps", 0) or 0)
            self._n_decisions = -(-max_steps // self.n_hold) if max_steps else 0
            self._decisions_left = np.zeros(self.num_envs, np.int64)
            self._err_sum = np.zeros(self.num_envs)
            self._err_n = np.zeros(self.num_envs, np.int64)
            self._u_max = np.array([float(p.u_max) for p in u.nominal_actuator_params], dtype=np.float64)
            self._u_last = np.zeros((self.num_envs, n), np.float64)  # applied command of the last env step
            self._fresh = np.ones(self.num_envs, bool)  # no env step yet in the episode

        # ---- resets ------------------------------------------------------------------------------
        def _episode_seeds(self, envs: NDArray[np.intp], seeds: list[int | None]) -> list[int | None]:
            """Seed of each env's next episode (the scheduled seed, or the given one / None)."""
            out: list[int | None] = [None] * self.num_envs
            for i in envs.tolist():
                if self.schedules is not None:
                    if seeds[i] is not None:
                        self.schedules[i].reseed(seeds[i])
                    out[i] = self.schedules[i].next()
                else:
                    out[i] = seeds[i]
            return out

        def _reset_envs(self, envs: NDArray[np.intp], seeds: list[int | None]) -> list[dict[str, Any]]:
            """Reset ``envs`` to new episodes; return their reset infos."""
            n = self.num_envs
            ep_seeds = self._episode_seeds(envs, seeds)
            if len(envs) == n:
                obs, info = self.vec.reset(seed=ep_seeds)
            else:
                mask = np.zeros(n, bool)
                mask[envs] = True
                obs, info = self.vec.reset(seed=ep_seeds, options={"reset_mask": mask})
            rows = obs[envs]
            self._obs[envs] = rows
            self.core.reset(envs)
            self.core.observe(rows, envs, start=True)
            self._feats[envs] = self.core.features(rows, envs)
            self._err_sum[envs] = 0.0
            self._err_n[envs] = 0
            self._fresh[envs] = True
            self._decisions_left[envs] = self._n_decisions
            infos = unbatch_rows(info, envs)
            for i, ri in zip(envs.tolist(), infos, strict=True):
                self._records[i] = info["episode"][i]
                ri["u_base"] = self.core.u_base[i].copy()
            return infos

        def _park(self, mask: NDArray[np.bool_]) -> None:
            """Put the ended sub-envs of ``mask`` back to the start of their episode (no draw)."""
            eps = [self._records[i] if mask[i] else None for i in range(self.num_envs)]
            self.vec.reset(options={"reset_mask": mask.copy(), "episode": eps})

        def reset(self) -> NDArray[np.float32]:
            """Reset every env (seeds from :meth:`seed` are used once); return the observations."""
            n = self.num_envs
            if self._obs is None:
                self._obs = np.zeros((n, self.n_actuators * layout.N_FIELDS), np.float32)
                self._feats = np.zeros((n,) + self.observation_space.shape, np.float32)
            envs = np.arange(n)
            infos = self._reset_envs(envs, list(self._seeds))
            for i, ri in enumerate(infos):
                self.reset_infos[i] = ri
            self._reset_seeds()
            self._reset_options()
            return self._feats.copy()

        # ---- steps -------------------------------------------------------------------------------
        def step_async(self, actions: NDArray) -> None:
            """Store the residual actions ``(n_envs, n_actuators)`` of the next :meth:`step_wait`."""
            self._actions = actions

        def step_wait(self) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_],
                                     list[dict[str, Any]]]:
            """Hold the residual actions for ``n_hold`` env steps in every env (see the module docstring)."""
            if self._obs is None:
                raise RuntimeError("call reset() before step()")
            n, na, nh, s = self.num_envs, self.n_actuators, self.n_hold, self.settings
            a = np.asarray(self._actions, dtype=np.float32)
            if a.shape != (n, na):
                raise ValueError(f"residual actions must have shape ({n}, {na}), got {a.shape}")
            core = self.core
            finite = core.decide(a)
            a_now, a_prev = core.a, core.a_prev
            ub = np.empty((nh, n, na), np.float32)
            res = np.empty((nh, n, na), np.float32)
            ua = np.empty((nh, n, na), np.float32)
            track = np.zeros(n)
            m = np.zeros(n, np.int64)
            term = np.zeros(n, bool)
            trunc = np.zeros(n, bool)
            active = np.ones(n, bool)
            all_active = True
            last_info: list[dict[str, Any] | None] = [None] * n
            err_sum, err_n = self._err_sum, self._err_n
            res_hold = core.residual()  # the residual is held: the same every env step of the hold
            res[:] = res_hold
            inv_na = float(na)  # means over the actuators as np.mean computes them: sum / n
            tv = np.zeros((n, na))
            u_last, fresh = self._u_last, self._fresh
            for k in range(nh):
                ub[k] = core.u_base
                u = core.applied(res_hold, out=ua[k])
                u64 = ua[k].astype(np.float64)
                if k == 0 and fresh.any():
                    u_last[fresh] = u64[fresh]  # first step of an episode: no jump counted
                    fresh[:] = False
                if all_active:
                    tv += np.abs(u64 - u_last)
                    u_last[:] = u64
                else:
                    act = np.flatnonzero(active)
                    tv[act] += np.abs(u64[act] - u_last[act])
                    u_last[act] = u64[act]
                if not all_active:
                    u = u.copy()
                    u[~active] = 0.0
                obs, _, te, tr, info = self.vec.step(u)
                ae = np.abs(np.asarray(info["e"], dtype=float))
                done = te | tr
                if all_active:
                    track += np.add.reduce(np.minimum(ae / s.error_scale, s.error_clip), axis=1) / inv_na
                    err_sum += np.add.reduce(ae, axis=1) / inv_na
                    err_n += 1
                    self._obs = obs
                    core.observe_all(obs)
                    if k < nh - 1 and not done.any():
                        continue
                else:
                    act = np.flatnonzero(active)
                    track[act] += np.minimum(ae / s.error_scale, s.error_clip).mean(axis=1)[act]
                    err_sum[act] += ae.mean(axis=1)[act]
                    err_n[act] += 1
                    rows = obs[act]
                    self._obs[act] = rows
                    core.observe(rows, act)
                ended = done & active
                done_now = np.flatnonzero(ended if k < nh - 1 else active)
                if len(done_now):
                    for i, row in zip(done_now.tolist(), unbatch_rows(info, done_now), strict=True):
                        last_info[i] = row
                        m[i] = k + 1
                term |= te & active
                trunc |= tr & active
                active &= ~ended
                all_active = bool(active.all())
                if not active.any():
                    break
                if k < nh - 1:
                    park = ~active & done
                    if park.any():
                        self._park(park)
            self._decisions_left -= 1
            feats = core.features(self._obs, self._all)
            af = a_now.astype(float)
            r_res = -s.residual_weight * (af ** 2).mean(axis=1)
            r_rate = -s.rate_weight * (((af - a_prev) / 2.0) ** 2).mean(axis=1)
            r_track = -track / m
            r_tv = -s.tv_weight * (tv * self._u_max / (m * self.dt)[:, None]).mean(axis=1)
            r_term = np.where(term, -s.error_clip * np.maximum(self._decisions_left, 0), 0.0)
            rewards = ((((r_track + r_res) + r_rate) + r_tv) + r_term).astype(np.float32)
            mean_err = err_sum / np.maximum(err_n, 1) * 1e3
            cols = zip(m.tolist(), r_track.tolist(), r_res.tolist(), r_rate.tolist(), r_tv.tolist(),
                       r_term.tolist(), mean_err.tolist(), (trunc & ~term).tolist(), (~finite).tolist(),
                       core.n_nonfinite.tolist(), strict=True)
            infos: list[dict[str, Any]] = []
            ubt, rest, uat = (np.ascontiguousarray(x.transpose(1, 0, 2)) for x in (ub, res, ua))
            for i, (mi, rk, rr, rt, rv, rm, me, tl, nf, nn) in enumerate(cols):
                info = last_info[i]
                info.update(
                    u_base=ubt[i, :mi], residual=rest[i, :mi], u_applied=uat[i, :mi],
                    reward_terms={"tracking": rk, "residual": rr, "rate": rt, "tv": rv, "termination": rm},
                    mean_abs_error_mm=me, residual_nonfinite=nf, residual_nonfinite_count=nn,
                )
                info["TimeLimit.truncated"] = tl
                infos.append(info)
            dones = term | trunc
            self._feats = feats
            if dones.any():
                ended = np.flatnonzero(dones)
                for i in ended.tolist():
                    infos[i]["terminal_observation"] = feats[i].copy()
                new_infos = self._reset_envs(ended, [None] * n)
                for i, ri in zip(ended.tolist(), new_infos, strict=True):
                    self.reset_infos[i] = ri
            return self._feats.copy(), rewards, dones, infos

        # ---- VecEnv plumbing ------------------------------------------------------------------------
        def close(self) -> None:
            """Close the vector env."""
            self.vec.close()

        def _indices(self, indices: Any) -> list[int]:
            if indices is None:
                return list(range(self.num_envs))
            if isinstance(indices, int | np.integer):
                return [int(indices)]
            return [int(i) for i in indices]

        def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
            """An attribute of the residual env (the same for every env index)."""
            if attr_name == "render_mode":
                return [None for _ in self._indices(indices)]
            if hasattr(self, attr_name):
                value = getattr(self, attr_name)
            else:
                value = getattr(self.vec.unwrapped, attr_name)
            return [value for _ in self._indices(indices)]

        def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
            """Attributes are shared by all envs of the batch: setting one per env is not supported."""
            raise AttributeError(f"ResidualVecEnv cannot set {attr_name!r} per env; its envs share one batch")

        def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                       **method_kwargs: Any) -> list[Any]:
            """Call a method of the underlying vector env once per requested index."""
            fn = getattr(self.vec.unwrapped, method_name)
            return [fn(*method_args, **method_kwargs) for _ in self._indices(indices)]

        def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
            """No Gymnasium wrapper is involved (use ``VecMonitor`` for episode statistics)."""
            return [False for _ in self._indices(indices)]

        def get_images(self) -> Sequence[NDArray | None]:
            """Rendering is not supported on the batched residual env."""
            return [None for _ in range(self.num_envs)]

    return ResidualVecEnv


_CLASS: type | None = None


def __getattr__(name: str) -> Any:
    if name == "ResidualVecEnv":
        global _CLASS
        if _CLASS is None:
            _CLASS = _make_class()
        return _CLASS
    raise AttributeError(name)


def _settings(base: str | None, residual_kwargs: dict[str, Any] | ResidualSettings | None
              ) -> ResidualSettings:
    if isinstance(residual_kwargs, ResidualSettings):
        d = dataclasses.asdict(residual_kwargs)
    else:
        d = dict(residual_kwargs or {})
    if "base" in d and d["base"] != base:
        raise ValueError(f"residual_kwargs['base']={d['base']!r} contradicts base={base!r}; pass the base "
                         "controller only as base")
    d["base"] = base
    return ResidualSettings.from_dict(d)


def make_vec_env(
    env_id: str,
    n_envs: int,
    base: str | None = "blf_dsc",
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    residual_kwargs: dict[str, Any] | ResidualSettings | None = None,
    batched: bool = True,
    seeds: Sequence[int] | range | None = None,
    cycle: bool = False,
) -> Any:
    """``n_envs`` residual envs on ``base`` as a stable-baselines3 ``VecEnv`` (module docstring).

    Parameters
    ----------
    env_id : str
        ``"ehagym/HydraulicArm-v0"`` or ``"ehagym/EHA-v0"``.
    n_envs : int
        Number of envs (>= 1).
    base : str or None
        Base controller (:data:`BASES`, or any name of :data:`agents.base.CONTROLLERS`); None: pure
        RL, ``u = clip(scale * a, -1, 1)``.
    seed : int
        Env ``i``'s first episode is seeded ``seed + i`` (with ``seeds``: its schedule's order).
    env_kwargs : dict or None
        Arguments of the env (``randomize``, ``episode_length``, ...).
    residual_kwargs : dict or ResidualSettings or None
        Fields of :class:`agents.residual.wrapper.ResidualSettings` other than ``base``.
    batched : bool
        True: one :class:`ResidualVecEnv` on the ehagym vector env; False: a ``DummyVecEnv`` of
        single :class:`agents.residual.wrapper.ResidualWrapper` envs (the same transitions).
    seeds : sequence of int or range or None
        Episode seeds to draw from (training or held-out seeds).
    cycle : bool
        Go through ``seeds`` in order (evaluation).

    Returns
    -------
    stable_baselines3.common.vec_env.VecEnv
    """
    from agents.base import CONTROLLERS

    if base is not None and base not in CONTROLLERS:
        raise ValueError(f"unknown base controller {base!r}; valid are None or one of {list(CONTROLLERS)}")
    if isinstance(n_envs, bool) or int(n_envs) != n_envs or n_envs < 1:
        raise ValueError(f"n_envs must be an int >= 1, got {n_envs!r}")
    settings = _settings(base, residual_kwargs)
    kwargs = dict(env_kwargs or {})
    if batched:
        return __getattr__("ResidualVecEnv")(env_id, int(n_envs), settings, seed=seed, env_kwargs=kwargs,
                                             seeds=seeds, cycle=cycle)
    from stable_baselines3.common.vec_env import DummyVecEnv

    import ehagym  # noqa: F401 - registers the ids

    def thunk(i: int) -> Any:
        def f() -> gym.Env:
            env = gym.make(env_id, **kwargs)
            return ResidualWrapper(env, settings, seeds=seeds, schedule_seed=seed + i, cycle=cycle)
        return f

    venv = DummyVecEnv([thunk(i) for i in range(int(n_envs))])
    venv.seed(seed)
    return venv

