"""``ehagym/EHA-v0``: one single-rod electrohydraulic actuator, eq. (6), driving a mass-spring load."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ehagym.envs._base import HydraulicEnv
from ehagym.envs._core import (
    EPISODE_VERSION,
    Episode,
    PlantModel,
    check_record_keys,
    record_references_and_seed,
)
from ehagym.physics import coupled as _coupled
from ehagym.physics import eha as _eha
from ehagym.physics.params import EHAParams, ParameterError, params_from_dict
from ehagym.scenario import loads as loads_mod
from ehagym.scenario import randomization as rz
from ehagym.scenario import references as refs_mod
from ehagym.scenario import sensors as sensors_mod
from ehagym.spec import EHASpec, ScenarioSpec

__all__ = ["EHAEnv", "EHAModel"]

Array = NDArray[np.float64]


class EHAModel(PlantModel):
    """The single EHA of eq. (6) with its spring ``K`` and the external load ``F_L(t)``."""

    name = "EHA-v0"
    plant = "eha"
    n_actuators = 1
    n_state = 5
    n_load = 1

    def __init__(
        self,
        nominal: EHAParams,
        references: tuple[refs_mod.Reference, ...],
        load: loads_mod.Load,
        randomize: bool,
    ) -> None:
        if load.dim != 1:
            raise ValueError("EHA-v0: the load must be a scalar force spec")
        self.nominal = nominal
        self.references = references
        self.load_spec = load
        self.randomize = bool(randomize)
        #: Ranges of the theta draw: the paper's bounds (the ``paper_bounds`` preset's, which the
        #: spec checks a named preset against).
        self.ranges = rz.preset("paper_bounds")

    @property
    def nominal_actuator_params(self) -> tuple[EHAParams, ...]:  # noqa: D102
        return (self.nominal,)

    @property
    def mounts(self) -> tuple[Any, ...]:  # noqa: D102
        return (sensors_mod.EHA_ENCODER_MOUNT,)

    def draw_episode(self, rng: np.random.Generator, cfg: ScenarioSpec) -> Episode:  # noqa: D102
        params = self.nominal
        if self.randomize:
            theta = tuple(rz.draw_theta(rng, self.ranges).values())
            params = self.nominal.with_theta(theta)
        load = self.load_spec.sample(rng)
        references = tuple(r.sample(rng) for r in self.references)
        sensor_seed = int(rng.integers(0, 2**63 - 1))
        return self._episode(params, load, references, sensor_seed, cfg)

    def _episode(
        self,
        params: EHAParams,
        load: loads_mod.Load,
        references: tuple[refs_mod.Reference, ...],
        sensor_seed: int,
        cfg: ScenarioSpec,
    ) -> Episode:
        t_end = cfg.termination.episode_length
        margin = loads_mod.eha_feasibility_margin(references[0], load, params, t_end=t_end)
        record = {
            "version": EPISODE_VERSION,
            "env": self.name,
            "plant": dataclasses.asdict(params),
            "load": load.to_dict(),
            "reference": [r.to_dict() for r in references],
            "sensor_seed": sensor_seed,
            "feasibility_margin": margin,
        }
        return Episode(
            record=record,
            params=params,
            actuators=(params,),
            references=references,
            load=load,
            sensor_seed=sensor_seed,
            feasibility_margin=margin,
        )

    def episode_from_record(self, record: dict[str, Any], cfg: ScenarioSpec) -> Episode:  # noqa: D102
        check_record_keys(
            record,
            ("plant", "load", "reference", "sensor_seed"),
            ("version", "env", "feasibility_margin", "start"),
        )
        if record.get("env", self.name) != self.name:
            raise ValueError(f"options['episode']['env'] is {record['env']!r}, this env is {self.name!r}")
        try:
            params = params_from_dict(EHAParams, record["plant"], where="options['episode']['plant']")
        except ParameterError as err:
            raise ValueError(str(err)) from None
        try:
            load = loads_mod.load_from_dict(record["load"])
        except ValueError as err:
            raise ValueError(f"options['episode']['load']: {err}") from None
        if load.dim != 1:
            raise ValueError("options['episode']['load'] must be a scalar load")
        references, seed = record_references_and_seed(record, 1)
        return self._episode(params, load, references, seed, cfg)

    def initial_state(self, ep: Episode, ref0: Array, load0: Array, start: str) -> Array:  # noqa: D102
        p: EHAParams = ep.params
        y0, yd0, ydd0 = (float(v) for v in ref0[:3, 0])
        f_l = float(load0[0])
        if start == "rest":
            return _eha.equilibrium_state(y0, p.K * y0 + f_l, p).reshape(5)
        hyd = p.m * ydd0 + p.b * yd0 + p.K * y0 + f_l
        p_a, p_b, x_v = _coupled._flow_balanced_pressures(np.array(hyd), np.array(yd0), p)
        return np.array([y0, yd0, float(p_a), float(p_b), float(x_v)])


def _build(spec: EHASpec) -> EHAModel:
    nominal = spec.plant.params
    refs = refs_mod.resolve_references(spec.reference, 1, 0.5 * nominal.L_max)
    randomize, _ = rz.resolve_randomize(spec.plant.randomize)  # a preset here has the paper's bounds
    if spec.load is None:
        load: loads_mod.Load = loads_mod.RandomLoad() if randomize else loads_mod.DEFAULT_EHA_LOAD
    else:
        load = loads_mod.load_from_dict(spec.load)
    return EHAModel(nominal, refs, load, randomize)


class EHAEnv(HydraulicEnv):
    r"""Position tracking with one single-rod electrohydraulic actuator (EHA), eq. (6) of the paper.

    ## Description

    A servo valve (first-order spool dynamics, eq. (5)) meters oil from a supply at ``p_s = 40 bar``
    into the two chambers of a single-rod cylinder (orifice flow (2), chamber continuity (3) with
    leakage); the piston drives the paper's mass-spring load (eq. (4): ``m = 3.511 kg``,
    ``K = 1000 N/m``, viscous damping ``b``) against an external load force ``F_L(t)`` (default
    ``300 + 100 sin(2 pi t) N``). The task is to make the cylinder position ``y`` follow a reference
    ``y_d(t)`` inside the usable stroke window ``+-L_max / 2 = +-29 mm`` (default: the paper's
    ``y_d = 29 sin(1.4 pi t) mm``). The plant is :func:`ehagym.physics.eha.derivative` (Table I
    parameters, ``docs/physics.md``), with the valve command and the load held over each control
    period (the load sampled at mid-period) and advanced by error-controlled sub-steps
    (``integrator="adaptive"``: RODAS4, within 1 um / 0.1 bar of Radau) or by fixed RK4 sub-steps
    of at most ``substep`` (``integrator="rk4"``, default
    :data:`ehagym.physics.integrate.DEFAULT_SUBSTEP` = 20 us; accurate in smooth tracking only),
    both the compiled kernels of :mod:`ehagym.physics.eha_kernels` and :mod:`ehagym.physics.arm_kernels`.

    ## Action Space

    ``Box(-1, 1, (1,), float32)``: the normalized valve command; the valve voltage is
    ``u = 10 V * a``. Values outside ``[-1, 1]`` are **clipped**; a NaN, an infinity or a wrong
    shape raises :class:`ValueError` before anything reaches the physics.

    | Num | Action                 | Min | Max | Type (Unit)            |
    |-----|------------------------|-----|-----|------------------------|
    | 0   | valve command ``u/u_max`` | -1  | 1   | normalized voltage (-) |

    ## Observation Space

    ``Box(-high, high, (12,), float32)`` laid out by :mod:`ehagym.envs.layout` (decode with
    ``layout.decode(obs, 1)``): each SI value divided by its scale, then clipped to the bound
    (clipped entries are counted in ``info["n_clipped_obs"]``). Nominal tracking stays within
    +-3. "Measured" entries pass through the sensor models (ideal by default).

    | Num | Observation                                   | Scale   | Min  | Max | Type (Unit)          |
    |-----|-----------------------------------------------|---------|------|-----|----------------------|
    | 0   | cylinder position ``y`` (measured), 0 = mid   | 0.02    | -2.5 | 2.5 | position (m)         |
    | 1   | cylinder velocity ``y'`` (measured)           | 0.1     | -20  | 20  | velocity (m/s)       |
    | 2   | cap-side pressure ``p_a`` (measured, gauge)   | 2e6     | -10  | 10  | pressure (Pa)        |
    | 3   | rod-side pressure ``p_b`` (measured, gauge)   | 2e6     | -10  | 10  | pressure (Pa)        |
    | 4   | spool position ``x_v``                        | 7.9e-3  | -1.5 | 1.5 | position (m)         |
    | 5   | reference ``y_d``                             | 0.02    | -2.5 | 2.5 | position (m)         |
    | 6   | reference velocity ``y_d'``                   | 0.1     | -20  | 20  | velocity (m/s)       |
    | 7   | reference acceleration ``y_d''``              | 1       | -50  | 50  | acceleration (m/s^2) |
    | 8   | reference jerk ``y_d'''``                     | 10      | -50  | 50  | jerk (m/s^3)         |
    | 9   | reference snap ``y_d''''``                    | 100     | -50  | 50  | snap (m/s^4)         |
    | 10  | tracking error ``y - y_d`` (measured)         | 1e-3    | -100 | 100 | position (m)         |
    | 11  | previous applied action                       | 1       | -1   | 1   | normalized (-)       |

    ``info`` (every step, SI; all per actuator arrays of shape ``(1,)`` unless noted):
    ``t`` (s), ``true_state`` ``[y, y', p_a, p_b, x_v]`` (5,), ``y``, ``ydot``, ``y_d``,
    ``reference`` (5, 1) ``[y_d .. y_d'''']``, ``e = y - y_d`` (true error), ``x3bar = p_a - v p_b``
    (Pa), ``p_a``, ``p_b`` (true chamber pressures, gauge, Pa), ``measured`` (dict ``y, ydot, p_a,
    p_b``), ``u`` (commanded voltage, V), ``load_force`` (``F_L`` held over the last period, N, shape
    (1,)), ``constraints`` (dict of signed arrays, > 0 means violated: ``z1 = |e| - k_c1``,
    ``x3bar_upper = x3bar - x3bar_bounds[1]``, ``x3bar_lower = x3bar_bounds[0] - x3bar``,
    ``cavitation = cavitation_pressure - min(p_a, p_b)`` (Pa), ``end_stop = |y| - stroke / 2`` (m,
    > 0: the piston is in an end stop's contact)), ``feasibility_margin`` (Pa; smallest distance of the
    load pressure the reference needs, ``(m y_d'' + b y_d' + K y_d + F_L) / A_a``, to the true plant's
    Remark-4 bounds; < 0: no controller can follow), ``reward_terms`` (dict), ``n_clipped_obs``,
    ``termination_reason`` (``""``, ``"end_stop"``, ``"cavitation"``, ``"non_finite"``). Using
    ``true_state`` in a controller is cheating and must be declared so.

    ## Rewards

    With the normalized action ``a``, its previous value ``a'`` and the true error ``e``:

    $$ r = -w_e \min(|e| / e_s, 1) - w_a a^2 - w_s ((a - a') / 2)^2 - w_c n_{viol} / 3 + r_{term} $$

    (means over the actuators), ``e_s = 10 mm``, weights ``w_e = 1``, ``w_a = 0.05``,
    ``w_s = 0.05``, ``w_c = 0.1`` (argument ``reward_weights``), ``n_viol`` the number of violated
    constraints (``z1``, ``x3bar_upper``, ``x3bar_lower``). Each term but the last is bounded by its
    weight, so a step costs at most ``w_e + w_a + w_s + w_c``; on termination
    ``r_term = -(w_e + w_a + w_s + w_c) * (steps left until the time limit)``: ending an episode
    early never pays better than the worst possible remainder. The terms are in
    ``info["reward_terms"]`` (``tracking``, ``action``, ``smoothness``, ``constraint``,
    ``termination``) and sum to the reward.

    ## Starting State

    ``start="reference"`` (default): on the reference at ``t = 0`` (``y = y_d(0)``,
    ``y' = y_d'(0)``) with the chamber pressures that produce the force the motion and the load
    need (``p_a A_a - p_b A_b = m y_d'' + b y_d' + K y_d + F_L``) and the spool opening at which
    both chambers' flows balance (``dp/dt = 0``), so a state-constrained controller starts inside
    its bounds (``z_1 = 0``). ``start="rest"``: at ``y_d(0)`` at rest, with the static pressures and
    the standing (leakage) spool opening. The previous action starts at the command that holds the
    initial spool position. The state is fixed by the episode's draws (plant, load, reference).

    ## Episode End

    ### Termination
    A physical failure: an end-stop impact (the piston beyond an end stop at ``+-40 mm`` by more
    than ``end_stop_tolerance`` = 0.1 mm, or reaching or touching it at more than ``impact_speed`` =
    0.05 m/s, judged from the speed at the last sample before the contact),
    cavitation (a chamber pressure below ``cavitation_pressure`` = -0.5 bar gauge), or a non-finite
    state (the state is then held at its last finite value, so the observation stays finite).
    ``terminate_on`` picks which of ``"end_stop"`` and ``"cavitation"`` end the episode (default
    both; ``[]`` lets the episode run on through them, to watch the violations in
    ``info["constraints"]``); a non-finite state always ends it (there is no state to go on from).

    ### Truncation
    The time limit ``episode_length`` (default 10 s = 10,000 steps at 1 ms; registered as
    ``max_episode_steps=10000``; when changing ``control_period`` or ``episode_length`` through
    ``gym.make`` pass ``max_episode_steps`` to match, the env truncates by itself as well).

    ## Arguments

    | Parameter             | Type            | Default       | Description (unit)                  |
    |-----------------------|-----------------|---------------|-------------------------------------|
    | `reference`           | str, spec, list | `"paper"`     | reference preset or spec (1)        |
    | `load`                | Load, dict      | None          | `F_L(t)` spec (2)                   |
    | `randomize`           | bool or str     | False         | randomized plant and load (3)       |
    | `sensors`             | str, dict       | None (ideal)  | sensor models (4)                   |
    | `effects`             | str, dict       | None (off)    | bench effects (7)                   |
    | `params`              | EHAParams, dict | Table I       | nominal plant                       |
    | `control_period`      | float           | 1e-3          | control period (s)                  |
    | `episode_length`      | float           | 10.0          | episode length (s)                  |
    | `substep`             | float or None   | None (20 us)  | largest RK4 sub-step (s)            |
    | `integrator`          | str             | `"adaptive"`  | `adaptive` or `rk4`                 |
    | `backend`             | str             | `"numba"`     | the compiled kernels (`auto`: the same) |
    | `threads`             | int or None     | None          | vector env's step threads (None: all) |
    | `start`               | str             | `"reference"` | `reference` or `rest`               |
    | `k_c1`                | float           | 1e-3          | position-error barrier (m)          |
    | `x3bar_margin`        | float           | 1e5           | margin inside Remark 4 (Pa)         |
    | `reward_weights`      | dict or None    | None          | reward weights (5)                  |
    | `end_stop_tolerance`  | float           | 1e-4          | end-stop penetration that ends (m)  |
    | `impact_speed`        | float           | 0.05          | end-stop impact speed that ends (m/s) |
    | `cavitation_pressure` | float           | -5e4          | chamber pressure that ends (Pa)     |
    | `terminate_on`        | list of str     | all three     | `end_stop`, `cavitation`, `non_finite` |
    | `render_mode`         | str or None     | None          | `rgb_array` or `human`              |
    | `spec`                | EHASpec, dict   | None          | scenario spec (6)                   |

    (1) A name of :data:`ehagym.scenario.references.PRESETS` (`paper`, `sine`, `steps`, `chirp`,
    `multisine`, `random`, `random_steps`), a :class:`~ehagym.scenario.references.Reference`, its
    dict, or a one-element list. (2) A :class:`~ehagym.scenario.loads.Load` or its dict; None:
    ``300 + 100 sin(2 pi t)`` N, or :class:`~ehagym.scenario.loads.RandomLoad` if ``randomize``.
    (3) Draws ``b, beta_e, beta_e C_tl, beta_e K_q`` uniformly within the paper's bounds
    (:data:`ehagym.scenario.randomization.PAPER_THETA_BOUNDS`); ``randomize="paper_bounds"`` (the
    preset of :data:`ehagym.scenario.randomization.PRESETS` with these ranges) draws the same. A
    preset with other theta ranges (``"default"``: the arm's ``b`` up to 2500 N s/m) raises
    :class:`ehagym.spec.SpecError` naming ``plant.randomize``: this env cannot honour it.
    (4) ``"ideal"``, ``"encoder8bit"``, ``"bench"`` or the fields of
    :class:`~ehagym.scenario.sensors.SensorConfig`. (5) ``tracking``, ``error_scale`` (m),
    ``action``, ``smoothness``, ``constraint``. (6) :class:`ehagym.spec.EHASpec` (or its
    ``to_dict`` / YAML form), the settings of every other argument grouped in sections; the other
    arguments override its fields (``EHASpec.kwarg_paths()`` maps each to its field). Every argument
    is validated by the spec: a bad value raises :class:`ehagym.spec.SpecError` naming the field and
    the allowed range. ``env.unwrapped.config`` is the resolved spec. (7) A name of
    :data:`ehagym.scenario.effects.PRESETS` or the fields of
    :class:`~ehagym.scenario.effects.EffectsConfig`: the valve command's dead band [V], hysteresis
    [V] and delay [control periods] and the sensors' delay [control periods], all off by default.

    ``reset(seed=...)`` draws the plant, load, reference and sensor seed from ``self.np_random``
    and returns them in ``info["episode"]`` (a plain, picklable dict); ``reset(options={"episode":
    record})`` replays that episode exactly, ``reset(options={"start": "rest"})`` overrides the
    starting state; other keys raise :class:`ValueError`.

    ``env.unwrapped`` exposes ``dt`` (s), ``n_actuators`` (1), ``nominal_actuator_params``
    (``(EHAParams(),)``: Table I, the model the paper's controller uses; never the randomized truth),
    ``k_c1`` (m) and ``x3bar_bounds`` (Pa).

    ## Vectorized environment

    ``gym.make_vec("ehagym/EHA-v0", num_envs=N, vectorization_mode="vector_entry_point")`` gives
    :class:`ehagym.envs.vector.EHAVectorEnv`: one physics call per batch, next-step autoreset.

    ## Version History

    * v0: initial version.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import ehagym
    >>> env = gym.make("ehagym/EHA-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, obs.dtype
    ((12,), dtype('float32'))
    >>> round(float(info["y_d"][0]), 6), round(float(info["e"][0]), 6)
    (0.0, 0.0)
    """

    def __init__(self, render_mode: str | None = None, spec: EHASpec | dict[str, Any] | None = None,
                 **overrides: Any) -> None:
        cfg = EHASpec.from_kwargs(spec, **overrides)
        super().__init__(_build(cfg), cfg, render_mode)
