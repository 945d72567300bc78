"""The residual mechanics, once, over ``N`` envs (rows): ``u = clip(u_base + scale * a, -1, 1)``.

:class:`ResidualCore` is what the training wrapper (:class:`agents.residual.wrapper.ResidualWrapper`,
the core with ``N = 1``), the training vector env (:class:`agents.residual.vec.ResidualVecEnv`) and
the harness controller (:class:`agents.residual.controller.ResidualController`) share, so that all
three apply the same commands and the first two give the same transitions bit for bit. This module
needs only numpy and :mod:`agents` (no torch, no SB3).

Timing. The base controller runs at the env's control rate (1 kHz: one call per env step); the
residual ``a`` is chosen every ``policy_period`` (default 10 ms) and held in between, so one
decision is ``n_hold = policy_period / dt`` env steps and an episode of 4 s is 400 decisions
(:meth:`ResidualCore.hold`). The reward of a decision is the **mean** over those env steps of the
per-step reward below (so its scale does not depend on ``n_hold``).

Reward (:func:`residual_reward`; per env step, then averaged over the hold)::

    r = -mean_i min(|e_i| / error_scale, error_clip)          tracking (true error, m)
        - residual_weight * mean_i a_i^2                        residual magnitude
        - rate_weight * mean_i ((a_i - a_prev_i) / 2)^2         residual rate (per decision)

plus, once per decision, the chatter term::

    r_tv = -tv_weight * mean_i TV_i,   TV_i = u_max_i * sum_k |u_k,i - u_k-1,i| / (m * dt)   [V/s]

the total variation of the **applied** command over the hold's ``m`` env steps (``m = n_hold``
except for a hold cut short by the end of the episode), in volts per second: the unit of the
harness's ``u_total_variation``, so ``mean`` over an episode of ``TV_i`` is that metric over the
whole episode. ``u_k-1`` of a hold's first step is the last applied command of the previous
decision; at the first step of an episode it is that step's own command (no jump is counted
from before the episode, as ``np.diff`` over the episode's commands counts none),

and, when the plant terminates (end stop, cavitation), ``-error_clip * (decisions left)``, so ending
an episode early is never cheaper than tracking badly to its end. The terms go into
``info["reward_terms"]``.

Observation (per actuator, then concatenated; the raw features below, normalized by
``VecNormalize`` during training): tracking error ``e`` [mm], its mean over the last hold [mm],
velocity error ``ydot - yd_1`` [cm/s], the reference ``y_d`` and its first three derivatives
(layout scaling), the base command ``u_base`` (normalized, x10), the previous residual ``a``, and
with ``include_pressures`` the two chamber pressures (layout scaling).

``info`` of every decision holds, per env step of the hold, ``u_base``, ``residual``
(``scale * a``) and ``u_applied`` (normalized commands, arrays ``(m, n_actuators)``),
``reward_terms``, ``mean_abs_error_mm`` (mean over actuators and the episode so far of ``|e|``, for
``Monitor(info_keywords=...)``), plus the last env step's info (``e``, ``constraints``, ...).

Safe residual: a residual action with a non-finite entry (a diverged policy) is replaced by zero,
so the base command is applied for that hold (and the residual rate is taken from zero);
``info["residual_nonfinite"]`` flags the decision and ``info["residual_nonfinite_count"]`` counts
such decisions in the episode.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ehagym.envs import layout

if TYPE_CHECKING:
    from agents.residual.wrapper import ResidualSettings

__all__ = ["FEATURES", "PRESSURE_FEATURES", "Hold", "ResidualCore", "hold_steps", "make_base", "n_features",
           "residual_reward", "running_sum"]

#: Features per actuator without pressures (see the module docstring), in order.
FEATURES = ("e_mm", "e_hold_mm", "edot_cms", "y_d", "yd_1", "yd_2", "yd_3", "u_base_x10", "a_prev")
#: Extra features per actuator with ``include_pressures``.
PRESSURE_FEATURES = ("p_a", "p_b")

_I = {name: layout.NAMES.index(name) for name in layout.NAMES}

#: ``step(u) -> (obs (N, n_obs), e (N, n_actuators), terminated (N,), truncated (N,), info)``: one env
#: step of every row (:meth:`ResidualCore.hold`).
StepFn = Callable[[NDArray[np.float32]], tuple[NDArray, NDArray, NDArray[np.bool_], NDArray[np.bool_], Any]]


def n_features(n_actuators: int, include_pressures: bool) -> int:
    """Length of the residual observation."""
    return n_actuators * (len(FEATURES) + (len(PRESSURE_FEATURES) if include_pressures else 0))


def hold_steps(policy_period: float, dt: float) -> int:
    """Env steps per residual decision: ``policy_period / dt``, which must be a positive integer.

    Raises
    ------
    ValueError
        If ``policy_period`` [s] is not a positive multiple of the control period ``dt`` [s].
    """
    ratio = policy_period / dt
    n_hold = int(round(ratio))
    if n_hold < 1 or abs(ratio - n_hold) > 1e-6 * max(1.0, ratio):
        raise ValueError(
            f"residual.policy_period={policy_period} s is not a positive multiple of the env's "
            f"control period dt={dt} s"
        )
    return n_hold


def make_base(settings: ResidualSettings, env: Any) -> Any:
    """The base controller of ``settings`` for ``env`` (a single or a vector env), or ``None`` (pure RL)."""
    if settings.base is None:
        return None
    from agents.base import make_controller

    return make_controller(settings.base, env, config=settings.base_config_mapping(), log_signals=False)


def running_sum(x: NDArray, m: NDArray[np.int64], start: NDArray | None = None) -> NDArray:
    """Per row ``i``, ``start[i] + x[0, i] + ... + x[m[i] - 1, i]``, added one after the other.

    The float order of a running sum ``s += x[k]`` over a row's ``m[i]`` steps (``x`` is
    ``(K, N, ...)``; the steps after a row's ``m[i]`` are not read), so a row's sum does not depend
    on how many steps the other rows took.
    """
    first = np.zeros((1,) + x.shape[1:]) if start is None else start[None]
    return np.add.accumulate(np.concatenate([first, x]), axis=0)[m, np.arange(x.shape[1])]


def residual_reward(
    settings: ResidualSettings, abs_e: NDArray, u: NDArray, m: NDArray[np.int64], a: NDArray,
    a_prev: NDArray, u_max: NDArray, dt: float, terminated: NDArray[np.bool_], decisions_left: NDArray,
) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
    """The reward of one decision per row and its terms (module docstring).

    Parameters
    ----------
    settings : ResidualSettings
        The weights and the error scale.
    abs_e : ndarray
        ``(K, N, n_actuators)`` ``|e|`` [m] of the hold's env steps; row ``i`` took the first ``m[i]``.
    u : ndarray
        ``(K + 1, N, n_actuators)`` float64 applied (normalized) commands: ``u[0]`` the one before
        the hold (a row's first command at the start of an episode), ``u[k + 1]`` env step ``k``'s.
    m : ndarray of int
        ``(N,)`` env steps of the hold.
    a, a_prev : ndarray
        ``(N, n_actuators)`` the decision's residual action and the previous one.
    u_max : ndarray
        ``(n_actuators,)`` valve voltage range [V].
    dt : float
        Control period [s].
    terminated : ndarray of bool
        ``(N,)`` the plant terminated during the hold.
    decisions_left : ndarray of int
        ``(N,)`` decisions left in the episode after this one.

    Returns
    -------
    (reward, terms)
        ``(N,)`` float64 rewards and the ``(N,)`` terms ``tracking``, ``residual``, ``rate``,
        ``tv``, ``termination`` (whose sum, in this order, is the reward).
    """
    s = settings
    na = float(abs_e.shape[-1])  # means over the actuators as np.mean computes them: sum / n
    track = running_sum(np.add.reduce(np.minimum(abs_e / s.error_scale, s.error_clip), axis=2) / na, m)
    tv = running_sum(np.abs(u[1:] - u[:-1]), m)
    af = a.astype(float)
    terms = {
        "tracking": -track / m,
        "residual": -s.residual_weight * (af ** 2).mean(axis=1),
        "rate": -s.rate_weight * (((af - a_prev) / 2.0) ** 2).mean(axis=1),
        "tv": -s.tv_weight * (tv * u_max / (m * dt)[:, None]).mean(axis=1),
        "termination": np.where(terminated, -s.error_clip * np.maximum(decisions_left, 0), 0.0),
    }
    reward = (((terms["tracking"] + terms["residual"]) + terms["rate"]) + terms["tv"]) + terms["termination"]
    return reward, terms


class Hold(NamedTuple):
    """One decision of every row (:meth:`ResidualCore.hold`)."""

    #: ``(N, n_obs)`` env observations of the hold's last env step of each row
    obs: NDArray
    #: ``(N, n_features)`` residual observations of those
    features: NDArray[np.float32]
    #: ``(N,)`` float64 rewards (:func:`residual_reward`)
    rewards: NDArray[np.float64]
    #: ``(N,)`` the plant terminated during the hold
    terminated: NDArray[np.bool_]
    #: ``(N,)`` the episode was truncated during the hold
    truncated: NDArray[np.bool_]
    #: per row, the last env step's info with the residual's entries (module docstring)
    infos: list[dict[str, Any]]


#: Per-row state of :class:`ResidualCore`: ``name -> (dtype, one value per actuator)``; every entry
#: starts an episode at zero, ``fresh`` at True and ``decisions_left`` at the episode's decisions.
_ROW_STATE = {
    "a": (np.float32, True),  # the held residual action
    "a_prev": (np.float32, True),  # the previous decision's
    "u_base": (np.float32, True),  # the base command of the next env step
    "_e_sum": (np.float64, True),  # sum and count of the observed errors since the last decision
    "_e_n": (np.int64, False),
    "_e_hold": (np.float64, True),  # their mean over the last hold (a feature)
    "n_nonfinite": (np.int64, False),  # non-finite policy outputs in the episode
    "err_sum": (np.float64, False),  # sum and count of mean_i |e_i| over the episode
    "err_n": (np.int64, False),
    "u_last": (np.float64, True),  # the applied command of the last env step
    "fresh": (np.bool_, False),  # no env step yet in the episode
    "decisions_left": (np.int64, False),
}


class ResidualCore:
    """The residual mechanics over ``N`` envs (rows): base controller, held residual, features, reward.

    :class:`agents.residual.vec.ResidualVecEnv` drives all ``N`` rows at once (:meth:`hold`), the
    training wrapper is the core of one row, and the harness controller
    (:class:`agents.residual.controller.ResidualController`) drives any subset of rows per call
    (``envs``), its episodes running side by side, and grows the rows with the batch (:meth:`grow`).
    Every row's arithmetic is the same whatever the other rows do, which makes the batched and the
    one-env-at-a-time transitions equal bit for bit.

    Parameters
    ----------
    env : gymnasium.Env or gymnasium.vector.VectorEnv
        The env (its ``unwrapped`` gives ``dt``, ``n_actuators``, the nominal actuator parameters
        and ``max_steps``); the base controller is built for it.
    settings : ResidualSettings
        Residual settings.
    n : int
        Rows to start with.
    """

    def __init__(self, env: Any, settings: ResidualSettings, n: int = 1) -> None:
        u = env.unwrapped
        self.settings = settings
        self.n_actuators = int(u.n_actuators)
        self.dt = float(u.dt)
        self.n_hold = hold_steps(settings.policy_period, self.dt)
        self.base = make_base(settings, env)
        self.scale = np.float32(settings.scale)
        #: valve voltage range per actuator [V] (the applied command times it is in volts)
        self.u_max = np.array([float(p.u_max) for p in u.nominal_actuator_params], dtype=np.float64)
        max_steps = int(getattr(u, "max_steps", 0) or 0)
        #: decisions of a whole episode (0: no step limit)
        self.n_decisions = -(-max_steps // self.n_hold) if max_steps else 0
        self._e_cols = np.arange(self.n_actuators) * layout.N_FIELDS + _I["e"]
        self.N = 0
        for name, (dtype, per_actuator) in _ROW_STATE.items():
            setattr(self, name, np.zeros((0, self.n_actuators) if per_actuator else 0, dtype))
        self.grow(n)

    def grow(self, n: int) -> None:
        """At least ``n`` rows (new rows start as :meth:`reset` leaves them)."""
        extra = n - self.N
        if extra <= 0:
            return
        old = self.N
        for name, (dtype, per_actuator) in _ROW_STATE.items():
            block = np.zeros((extra, self.n_actuators) if per_actuator else extra, dtype)
            setattr(self, name, np.concatenate([getattr(self, name), block]))
        self.N = n
        self._all = np.arange(n, dtype=np.int64)
        self.reset(self._all[old:])

    def reset(self, envs: NDArray[np.intp]) -> None:
        """Start of an episode in the rows ``envs``: zero residual, error sums and counts."""
        for name in _ROW_STATE:
            getattr(self, name)[envs] = 0
        self.fresh[envs] = True
        self.decisions_left[envs] = self.n_decisions

    def start(self, obs: NDArray, envs: NDArray[np.intp]) -> NDArray[np.float32]:
        """New episodes in the rows ``envs`` from their first env observations; return their features."""
        self.reset(envs)
        self.observe(obs, envs, start=True)
        return self.features(obs, envs)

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
            if self.N == 1:  # the controller's one-env call: the same law step, without the row checks
                u = self.base.predict(obs[0])[0]
                self.u_base = np.asarray(u, np.float32).reshape(1, self.n_actuators)
            else:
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
        if envs is None:
            have = self._e_n > 0
            self._e_hold[have] = self._e_sum[have] / self._e_n[have, None]
            self._e_sum[:] = 0.0
            self._e_n[:] = 0
        else:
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

    def hold(self, a: NDArray, step: StepFn,
             rows: Callable[[Any, NDArray[np.intp]], list[dict[str, Any]]],
             park: Callable[[NDArray[np.bool_]], None] | None = None) -> Hold:
        """One decision of every row: the residual actions ``a`` held for ``n_hold`` env steps.

        Parameters
        ----------
        a : ndarray
            ``(N, n_actuators)`` residual actions in ``[-1, 1]`` (clipped; non-finite rows: zero).
        step : callable
            ``step(u) -> (obs, e, terminated, truncated, info)``: one env step of every row with the
            applied commands ``u`` ``(N, n_actuators)``, the true tracking errors ``e``
            ``(N, n_actuators)``.
        rows : callable
            ``rows(info, idx)``: the info dicts of the rows ``idx`` of a ``step``'s ``info``.
        park : callable or None
            ``park(mask)``: the rows of ``mask`` ended their episode before the hold's last env step
            while others go on; the env must keep stepping them (their results are discarded, the
            valve closed) without drawing from their generators. Needed with more than one row.

        Returns
        -------
        Hold
            Observations, features, rewards, episode ends and infos of every row; a row whose
            episode ended must be restarted (:meth:`start`) before the next decision.
        """
        n, na, nh = self.N, self.n_actuators, self.n_hold
        if park is None and n > 1:
            raise ValueError("a hold of several rows needs park (rows may end before the others)")
        finite = self.decide(a)
        ub = np.empty((nh, n, na), np.float32)
        res = np.empty((nh, n, na), np.float32)
        ua = np.empty((nh, n, na), np.float32)
        err = np.empty((nh, n, na))
        m = np.zeros(n, np.int64)
        term = np.zeros(n, bool)
        trunc = np.zeros(n, bool)
        active = np.ones(n, bool)
        all_active = True
        last_info: list[Any] = [None] * n
        res_hold = self.residual()  # the residual is held: the same every env step of the hold
        res[:] = res_hold
        last_obs: NDArray = np.empty(0)
        for k in range(nh):
            ub[k] = self.u_base
            u = self.applied(res_hold, out=ua[k])
            if not all_active:
                u = u.copy()
                u[~active] = 0.0
            obs, err[k], te, tr, info = step(u)
            done = te | tr
            if all_active:
                last_obs = obs
                self.observe_all(obs)
                if k < nh - 1 and not done.any():
                    continue
            else:
                act = np.flatnonzero(active)
                last_obs[act] = obs[act]
                self.observe(obs[act], act)
            ended = done & active
            done_now = np.flatnonzero(ended if k < nh - 1 else active)
            if len(done_now):
                for i, row in zip(done_now.tolist(), rows(info, done_now), strict=True):
                    last_info[i] = row
                    m[i] = k + 1
            term |= te & active
            trunc |= tr & active
            active &= ~ended
            all_active = bool(active.all())
            if not active.any():
                break
            if k < nh - 1:
                parked = ~active & done
                if parked.any():
                    park(parked)
        steps = k + 1
        abs_e = np.abs(err[:steps])
        u_prev = np.where(self.fresh[:, None], ua[0], self.u_last)  # an episode's first step: no jump
        u = np.concatenate([u_prev[None], ua[:steps]]).astype(np.float64)
        self.u_last = u[m, self._all]
        self.fresh[:] = False
        self.err_sum = running_sum(np.add.reduce(abs_e, axis=2) / float(na), m, self.err_sum)
        self.err_n += m
        self.decisions_left -= 1
        rewards, terms = residual_reward(self.settings, abs_e, u, m, self.a, self.a_prev, self.u_max, self.dt,
                                         term, self.decisions_left)
        mean_err = self.err_sum / np.maximum(self.err_n, 1) * 1e3
        names = list(terms)
        cols = zip(m.tolist(), *(terms[k].tolist() for k in names), mean_err.tolist(), (~finite).tolist(),
                   self.n_nonfinite.tolist(), strict=True)
        ubt, rest, uat = (np.ascontiguousarray(x.transpose(1, 0, 2)) for x in (ub, res, ua))
        for i, (mi, *vals, me, nf, nn) in enumerate(cols):
            last_info[i].update(
                u_base=ubt[i, :mi], residual=rest[i, :mi], u_applied=uat[i, :mi],
                reward_terms=dict(zip(names, vals, strict=True)),
                mean_abs_error_mm=me, residual_nonfinite=nf, residual_nonfinite_count=nn,
            )
        return Hold(last_obs, self.features(last_obs, self._all), rewards, term, trunc, last_info)
