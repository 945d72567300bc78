"""``ehagym/HydraulicArm-v0``: the paper's two-link arm driven by two EHAs (the bench of section IV)."""

from __future__ import annotations

import copy
import dataclasses
import json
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
from ehagym.physics.coupled import ArmPlantParams
from ehagym.physics.effects import PlantEffects, extend_state
from ehagym.physics.params import EHAParams, ParameterError
from ehagym.scenario import feasibility as feas
from ehagym.scenario import loads as loads_mod
from ehagym.scenario import randomization as rz
from ehagym.scenario import references as refs_mod
from ehagym.scenario.loads import tip_load
from ehagym.spec import ArmSpec, ScenarioSpec

__all__ = ["HydraulicArmEnv", "ArmModel"]

Array = NDArray[np.float64]


class ArmModel(PlantModel):
    """The coupled plant of :mod:`ehagym.physics.coupled` with a tip load (world frame)."""

    name = "HydraulicArm-v0"
    plant = "arm"
    n_actuators = 2
    n_state = _coupled.N_STATE
    n_load = 2

    def __init__(
        self,
        base: ArmPlantParams,
        references: tuple[refs_mod.Reference, ...],
        tip_load: loads_mod.Load | None,
        randomize: bool,
        randomization: rz.RandomizationConfig,
        effects: PlantEffects | None = None,
    ) -> None:
        self.base = base
        #: The plant's bench effects (``None``: none; the physics stage packs them with each plant)
        self.effects = effects if effects is not None and effects.on else None
        #: ``10 + n_extra``: the spool velocities and the supply pressure when the effects add them
        self.n_state = _coupled.N_STATE + (self.effects.n_extra if self.effects is not None else 0)
        self.references = references
        self.tip_load = tip_load
        self.randomize = bool(randomize)
        self.randomization = randomization
        self._mount_consts: list[tuple[float, ...]] | None = None
        # nominal draws by (horizon, references): without randomization every episode of the same
        # references has the same plant and feasibility margins (a pure function of them)
        self._nominal: dict[tuple[Any, ...], dict[str, Any]] = {}

    @property
    def nominal_actuator_params(self) -> tuple[EHAParams, ...]:
        """Eq. (6) per actuator with Table I's ``m_1f`` / ``m_2f`` (the link masses) and ``K = 0``."""
        arm = self.base.arm
        return (
            dataclasses.replace(self.base.upper, m=arm.m1, K=0.0),
            dataclasses.replace(self.base.fore, m=arm.m2, K=0.0),
        )

    @property
    def mounts(self) -> tuple[Any, ...]:  # noqa: D102
        return self.base.arm.mounts

    def _reference_fn(self, references: tuple[refs_mod.Reference, ...]) -> Any:
        def fn(t: Array) -> tuple[Array, Array, Array]:
            r = np.stack([ref.evaluate(t) for ref in references], axis=-1)  # (5,) + t.shape + (2,)
            return r[0], r[1], r[2]

        return fn

    def draw_episode(self, rng: np.random.Generator, cfg: ScenarioSpec) -> Episode:  # noqa: D102
        references = tuple(r.sample(rng) for r in self.references)
        if self.randomize:
            d = rz.draw(rng, self.randomization, self.base, reference=self._reference_fn(references))
        else:
            key = (self.randomization.horizon,
                   tuple(json.dumps(r.to_dict(), sort_keys=True) for r in references))
            d = self._nominal.get(key)
            if d is None:
                d = rz.nominal_draw(
                    self.base, horizon=self.randomization.horizon, reference=self._reference_fn(references)
                )
                if len(self._nominal) >= 16:
                    self._nominal.clear()
                self._nominal[key] = d
            d = copy.deepcopy(d)
        plant = {k: d[k] for k in ("upper", "fore", "m_payload", "p_s")}
        load = self.tip_load.sample(rng) if self.tip_load is not None else loads_mod.load_from_dict(d["load"])
        sensor_seed = int(rng.integers(0, 2**63 - 1))
        margins = None if self.tip_load is not None else d["feasibility_margins"]
        return self._episode(plant, load, references, sensor_seed, cfg, margins)

    def _episode(
        self,
        plant: dict[str, Any],
        load: loads_mod.Load,
        references: tuple[refs_mod.Reference, ...],
        sensor_seed: int,
        cfg: ScenarioSpec,
        margins: list[float] | None = None,
    ) -> Episode:
        params = rz.plant_from_draw(plant, self.base)
        if margins is None:
            rep = feas.feasibility_report(
                params,
                self._reference_fn(references),
                lambda t: np.moveaxis(load.evaluate(t), 0, -1),
                t_end=self.randomization.horizon,
            )
            margins = [float(v) for v in rep.margins]
        margin = float(min(margins))
        record = {
            "version": EPISODE_VERSION,
            "env": self.name,
            "plant": plant,
            "load": load.to_dict(),
            "reference": [r.to_dict() for r in references],
            "sensor_seed": sensor_seed,
            "feasibility_margin": margin,
            "feasibility_margins": list(margins),
        }
        return Episode(
            record=record,
            params=params,
            actuators=params.actuators,
            references=references,
            load=load,
            sensor_seed=sensor_seed,
            feasibility_margin=margin,
        )

    def episode_from_record(self, record: dict[str, Any], cfg: ScenarioSpec) -> Episode:  # noqa: D102
        check_record_keys(
            record,
            ("plant", "load", "reference", "sensor_seed"),
            ("version", "env", "feasibility_margin", "feasibility_margins", "start"),
        )
        if record.get("env", self.name) != self.name:
            raise ValueError(f"options['episode']['env'] is {record['env']!r}, this env is {self.name!r}")
        plant = record["plant"]
        check_plant = {"upper", "fore", "m_payload", "p_s"}
        if not isinstance(plant, dict) or set(plant) != check_plant:
            got = sorted(plant) if isinstance(plant, dict) else type(plant).__name__
            raise ValueError(
                f"options['episode']['plant'] must have the keys {sorted(check_plant)}, got {got}"
            )
        for joint in ("upper", "fore"):
            keys = {"b", "beta_e", "beta_e_C_tl", "beta_e_K_q"}
            if not isinstance(plant[joint], dict) or set(plant[joint]) != keys:
                raise ValueError(f"options['episode']['plant']['{joint}'] must have the keys {sorted(keys)}")
        try:
            rz.plant_from_draw(plant, self.base)
        except (ParameterError, ValueError, TypeError) as err:
            raise ValueError(f"options['episode']['plant']: {err}") from None
        try:
            load = tip_load(record["load"])
        except ValueError as err:
            raise ValueError(f"options['episode']['load']: {err}") from None
        if load is None:
            raise ValueError("options['episode']['load'] must be a tip-load spec")
        references, seed = record_references_and_seed(record, 2)
        return self._episode(dict(plant), load, references, seed, cfg)

    def initial_state(self, ep: Episode, ref0: Array, load0: Array, start: str) -> Array:  # noqa: D102
        y, yd, ydd = ref0[0], ref0[1], ref0[2]
        if start == "rest":
            yd, ydd = np.zeros(2), np.zeros(2)
        x = _coupled.equilibrium_state(y, ep.params, yd, ydd, load0).reshape(_coupled.N_STATE)
        if self.effects is None:
            return x
        return extend_state(x, self.effects, ep.params.upper.p_s)


def _plant(spec: ArmPlantParams | dict[str, Any] | None) -> ArmPlantParams:
    if spec is None:
        return _coupled.load_arm_plant_params()
    if isinstance(spec, ArmPlantParams):
        return spec
    raise ValueError(f"plant must be None or an ArmPlantParams, got {type(spec).__name__}")


def _build(spec: ArmSpec) -> ArmModel:
    p = spec.plant
    base = _plant(p.params)
    if base.arm.mounts[0] != base.arm.shoulder:  # pragma: no cover - mounts are (shoulder, elbow)
        raise ValueError("unexpected mount order")
    refs = refs_mod.resolve_references(spec.reference, 2, 0.5 * min(a.L_max for a in base.actuators))
    randomize, _ = rz.resolve_randomize(p.randomize)
    fx = spec.effects
    plant_fx = PlantEffects(**{f.name: getattr(fx, f.name) for f in dataclasses.fields(PlantEffects)})
    return ArmModel(base, refs, tip_load(spec.load), randomize, spec.ranges, plant_fx)


class HydraulicArmEnv(HydraulicEnv):
    r"""Cylinder-position tracking on the paper's two-DOF hydraulic arm (two EHAs, section IV).

    ## Description

    A two-link arm in a vertical plane (upper arm, forearm, a 1 kg payload disc at the forearm tip)
    is driven by two single-rod EHAs through triangle mounts (the upper arm's is the paper's
    ``a_1 = 0.322 m``, ``b_1 = 0.045 m``; geometry, masses and inertias in ``docs/arm.md`` and
    :mod:`ehagym.physics.arm`). Each actuator is the valve-cylinder model of eq. (2)-(5); the arm's
    rigid-body dynamics load the cylinders (gravity on the cap side, reflected inertia, coupling).
    The task is the paper's: each cylinder position follows its reference inside
    ``+-L_max / 2 = +-29 mm`` (default ``y_1d = 29 sin(1.4 pi t) mm``, ``y_2d = 29 sin(2 pi t) mm``
    around mid-stroke). The plant is :func:`ehagym.physics.coupled.derivative`, stepped as in
    ``EHA-v0`` (``integrator``, ``backend``) with the valve commands and the tip force held over
    each control period (the force sampled at mid-period).
    Index 0 is the upper arm (shoulder), 1 the forearm (elbow).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: the normalized valve commands, ``u_i = 10 V * a_i``. Values
    outside ``[-1, 1]`` are **clipped**; NaN, infinities or a wrong shape raise
    :class:`ValueError` before anything reaches the physics.

    | Num | Action                            | Min | Max | Type (Unit)            |
    |-----|-----------------------------------|-----|-----|------------------------|
    | 0   | upper-arm valve command ``u1/u_max`` | -1  | 1   | normalized voltage (-) |
    | 1   | forearm valve command ``u2/u_max``   | -1  | 1   | normalized voltage (-) |

    ## Observation Space

    ``Box(-high, high, (24,), float32)``: the 12 fields of :mod:`ehagym.envs.layout` for the upper
    arm (indices 0-11), then for the forearm (12-23); decode with ``layout.decode(obs, 2)``.

    | Num | Observation | Scale | Min | Max | Type (Unit) |
    |-----|-------------|-------|-----|-----|-------------|
    | 0 / 12 | cylinder position ``y_i`` (measured), 0 = mid | 0.02 | -2.5 | 2.5 | position (m) |
    | 1 / 13 | cylinder velocity ``y_i'`` (measured) | 0.1 | -20 | 20 | velocity (m/s) |
    | 2 / 14 | cap-side pressure ``p_ai`` (measured, gauge) | 2e6 | -10 | 10 | pressure (Pa) |
    | 3 / 15 | rod-side pressure ``p_bi`` (measured, gauge) | 2e6 | -10 | 10 | pressure (Pa) |
    | 4 / 16 | spool position ``x_vi`` | 7.9e-3 | -1.5 | 1.5 | position (m) |
    | 5 / 17 | reference ``y_id`` | 0.02 | -2.5 | 2.5 | position (m) |
    | 6 / 18 | reference velocity | 0.1 | -20 | 20 | velocity (m/s) |
    | 7 / 19 | reference acceleration | 1 | -50 | 50 | acceleration (m/s^2) |
    | 8 / 20 | reference jerk | 10 | -50 | 50 | jerk (m/s^3) |
    | 9 / 21 | reference snap | 100 | -50 | 50 | snap (m/s^4) |
    | 10 / 22 | tracking error ``y_i - y_id`` (measured) | 1e-3 | -100 | 100 | position (m) |
    | 11 / 23 | previous applied action | 1 | -1 | 1 | normalized (-) |

    The measured cylinder positions come from the joint angles through the mounts (with the 8-bit
    encoder when ``sensors`` enables it, as on the bench). ``info`` as for ``EHA-v0`` with arrays
    of shape ``(2,)`` per actuator, ``true_state`` the coupled state
    ``[q1, q2, q1', q2', p_a1, p_b1, x_v1, p_a2, p_b2, x_v2]`` (rad, rad/s, Pa, m), ``load_force``
    the world-frame tip force ``(f_x, f_y)`` [N], and ``feasibility_margin`` the smallest distance of
    the load pressure the references need (arm inverse dynamics,
    :mod:`ehagym.scenario.feasibility`) to the true plant's Remark-4 bounds over the episode [Pa];
    ``info["episode"]["feasibility_margins"]`` gives it per actuator.

    ## Rewards

    As ``EHA-v0``: ``r = -w_e mean_i min(|e_i| / e_s, 1) - w_a mean_i a_i^2
    - w_s mean_i ((a_i - a_i') / 2)^2 - w_c n_viol / 6 + r_term`` (``n_viol`` of the six
    constraint values), terms in ``info["reward_terms"]``, the termination term
    ``-(w_e + w_a + w_s + w_c) * (steps left)``.

    ## Starting State

    ``start="reference"`` (default): both cylinders on their references at ``t = 0`` (positions and
    velocities), with the chamber pressures whose force equals the arm's inverse dynamics plus the
    viscous friction and the spool openings at which the chambers' flows balance
    (:func:`ehagym.physics.coupled.equilibrium_state`). ``start="rest"``: at the references'
    initial positions, at rest, holding the arm against gravity.

    ## Episode End

    ### Termination
    As ``EHA-v0``: an end-stop impact on either cylinder (beyond ``+-40 mm`` by more than
    ``end_stop_tolerance``, or reaching or touching it faster than ``impact_speed``), cavitation
    (a chamber below ``cavitation_pressure``) or a non-finite state; ``terminate_on`` picks which of
    the first two end the episode (``[]``: neither; the violations stay visible in
    ``info["constraints"]["end_stop"]`` and ``["cavitation"]``).

    ### Truncation
    ``episode_length`` (default 10 s, the common period of the paper's references;
    ``max_episode_steps=10000`` at 1 ms).

    ## Arguments

    As ``EHA-v0`` (``reference``, ``sensors``, ``effects``, ``control_period``, ``episode_length``,
    ``substep``, ``backend``, ``threads``, ``integrator``, ``start``, ``k_c1``, ``x3bar_margin``,
    ``reward_weights``, ``end_stop_tolerance``, ``impact_speed``, ``cavitation_pressure``,
    ``terminate_on``, ``render_mode``; a single reference is used for both actuators, a list of two
    gives one each), and:

    | Parameter       | Type                     | Default | Description                                     |
    |-----------------|--------------------------|---------|-------------------------------------------------|
    | `randomize`     | bool or str              | False   | draw plant and tip load per episode (1)         |
    | `randomization` | str, dict, RandomizationConfig | None | ranges of the draws (1)                   |
    | `tip_load`      | dict, VectorLoad or None | None    | tip force (2); None: none, or the drawn one     |
    | `plant`         | ArmPlantParams or None   | None    | nominal plant (``configs/paper.yaml``)          |
    | `spec`          | ArmSpec, dict or None    | None    | scenario spec, overridden by the arguments (3)  |

    (1) :func:`ehagym.scenario.randomization.draw`: per actuator the four uncertain parameters
    within the paper's bounds (``b`` in 1500-2500 N s/m by default), payload mass 0.5-1.5 kg,
    supply pressure 38-42 bar and a tip load (none, constant, step, sinusoid or smooth random, up
    to 5 N per axis); ``randomization`` overrides the ranges (fields of
    :class:`~ehagym.scenario.randomization.RandomizationConfig`; its ``horizon`` defaults to
    ``episode_length``). Presets by name (:data:`ehagym.scenario.randomization.PRESETS`):
    ``randomize="paper_bounds"`` (or ``randomize=True, randomization="paper_bounds"``) draws theta
    over the paper's full bounds (``b`` 1500-3000 N s/m), the other ranges as the default;
    ``randomize=True`` is the preset ``"default"``. A dict may name its base preset under
    ``"preset"`` (``{"preset": "paper_bounds", "m_payload": [1.0, 1.0]}``); a preset named both in
    ``randomize`` and ``randomization`` must agree.
    (2) A two-component :class:`~ehagym.scenario.loads.VectorLoad` (world frame, N) or its dict,
    e.g. ``{"type": "vector", "components": [{"type": "constant", "value": 0.0}, {"type": "sine",
    "offset": 0.0, "amplitude": -5.0, "frequency": 1.0, "phase": 0.0}]}``.
    (3) :class:`ehagym.spec.ArmSpec` (or its ``to_dict`` / YAML form), as ``EHA-v0``'s ``spec``:
    ``tip_load`` is its field ``load``, ``plant`` its ``plant.params``.

    ``env.unwrapped.nominal_actuator_params`` is the paper's controller model of each actuator:
    Table I eq. (6) with ``m = m_1f = 3.511 kg`` (upper arm) and ``m_2f = 1.739 kg`` (forearm),
    ``K = 0`` (the arm has no spring), nominal ``b``, ``beta_e``, ... -- never the randomized
    truth (its moving masses are the piston and rod, its load is the arm).

    ## Vectorized environment

    :class:`ehagym.envs.vector.HydraulicArmVectorEnv` (``gym.make_vec(...,
    vectorization_mode="vector_entry_point")``): one coupled-plant call per batch.

    ## Version History

    * v0: initial version.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import ehagym
    >>> env = gym.make("ehagym/HydraulicArm-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["e"].tolist()
    ((24,), [0.0, 0.0])
    >>> [p.m for p in env.unwrapped.nominal_actuator_params]
    [3.511, 1.739]
    """

    def __init__(self, render_mode: str | None = None, spec: ArmSpec | dict[str, Any] | None = None,
                 **overrides: Any) -> None:
        cfg = ArmSpec.from_kwargs(spec, **overrides)
        super().__init__(_build(cfg), cfg, render_mode)
