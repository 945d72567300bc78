"""Effects a real EHA bench has and the paper's model leaves out, as scenario options (all off by default).

:class:`EffectsConfig` (the scenario's ``effects`` section, argument ``effects``) holds the effects
that act between the controller and the plant, stages of the env step
(:mod:`ehagym.envs._kernels`):

* ``dead_band`` [V]: the valve's overlap as a dead band of the command, ``u -> 0`` for
  ``|u| <= dead_band`` and ``u -> u - sign(u) dead_band`` outside;
* ``hysteresis`` [V]: a play of this width on the command (the output moves only once the input
  leaves ``[out - h/2, out + h/2]``);
* ``actuation_delay`` [control periods]: the valve gets the command of that many periods before;
* ``measurement_delay`` [control periods]: the controller sees the sensor readings (position,
  velocity, both pressures) of that many periods before.

Every effect off (its main value 0) gives the paper's plant bit for bit. :data:`RANGES` gives each
effect's nominal value, range and source; :data:`PRESETS` names settings (``"none"``, the default,
and the shipped preset files). The plant's effects are modelled for the arm
(``ehagym/HydraulicArm-v0``); the single EHA takes the stages only.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Any

from pydantic import Field
from pydantic.dataclasses import dataclass

from ehagym.physics.effects import RANGES as PLANT_RANGES
from ehagym.physics.effects import PlantEffects
from ehagym.physics.params import CONFIG, params_from_dict

__all__ = ["EffectsConfig", "PRESETS", "RANGES", "effects_config"]


@dataclass(config=CONFIG)
class EffectsConfig(PlantEffects):
    """The bench effects of a scenario (see the module docstring); the defaults are all off.

    The plant's fields are those of :class:`~ehagym.physics.effects.PlantEffects`.

    Attributes
    ----------
    dead_band : float
        Half-width of the valve command's dead band [V] (0: none).
    hysteresis : float
        Width of the play on the valve command [V] (0: none).
    actuation_delay : int
        Delay of the valve command [control periods] (0: none).
    measurement_delay : int
        Delay of the sensor readings [control periods] (0: none).
    """

    dead_band: Annotated[float, Field(ge=0.0, le=10.0, allow_inf_nan=False,
                                      description="valve command dead band half-width [V]")] = 0.0
    hysteresis: Annotated[float, Field(ge=0.0, le=10.0, allow_inf_nan=False,
                                       description="valve command hysteresis width [V]")] = 0.0
    actuation_delay: Annotated[int, Field(ge=0, le=50,
                                          description="valve command delay [control periods]")] = 0
    measurement_delay: Annotated[int, Field(ge=0, le=50, description="sensor delay [control periods]")] = 0

    @property
    def stages_on(self) -> bool:
        """True when an effect of the env step's stages is on."""
        return any(v != 0 for v in (self.dead_band, self.hysteresis, self.actuation_delay,
                                    self.measurement_delay))

    @property
    def plant_on(self) -> bool:
        """True when an effect of the plant's equations is on."""
        return PlantEffects.on.fget(self)  # type: ignore[attr-defined]

    @property
    def on(self) -> bool:
        """True when any effect is on."""
        return self.plant_on or self.stages_on

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form."""
        return dataclasses.asdict(self)


#: Per field: (nominal value when on, (low, high) physical range, source): the plant's
#: (:data:`ehagym.physics.effects.RANGES`), then the stages'.
RANGES: dict[str, tuple[float, tuple[float, float], str]] = {
    **PLANT_RANGES,
    "dead_band": (0.1, (0.0, 0.3), "Moog D633 class: zero-lapped spool, overlap up to ~3 % of the "
                  "+-10 V command"),
    "hysteresis": (0.02, (0.0, 0.05), "Moog D633 class: hysteresis < 0.2 % of rated input, threshold "
                   "< 0.1 %; up to 0.5 % allowed for wear"),
    "actuation_delay": (1, (0, 3), "a digital controller's one-sample computation delay, up to a "
                        "few samples of fieldbus and valve electronics at 1 kHz"),
    "measurement_delay": (1, (0, 3), "one sample of encoder / pressure acquisition, up to a few "
                          "with filtering at 1 kHz"),
}

def _shipped() -> dict[str, EffectsConfig]:
    """The preset files ``configs/effects/<name>.yaml`` (``bench_real``: ``ehagym calibrate``'s fit)."""
    from ehagym.configs import ROOT
    from ehagym.physics.params import load_yaml

    folder = ROOT / "effects"
    if not folder.is_dir():
        return {}
    return {f.name[:-5]: params_from_dict(EffectsConfig, load_yaml(f), where=f"effects preset {f.name}")
            for f in sorted(folder.iterdir(), key=lambda f: f.name) if f.name.endswith(".yaml")}


#: Named settings: ``"none"`` (every effect off, the default) and the shipped preset files
#: (``"bench_real"``: the effects fitted on the PI row of Table II, :mod:`ehagym.evaluation.calibration`).
PRESETS: dict[str, EffectsConfig] = {"none": EffectsConfig(), **_shipped()}


def effects_config(spec: None | str | dict[str, Any] | EffectsConfig) -> EffectsConfig:
    """Build an :class:`EffectsConfig` from ``None`` (all off), a preset name, a dict of fields or a config.

    Raises
    ------
    ValueError
        On an unknown preset name or key (the valid ones are listed).
    """
    if spec is None:
        return EffectsConfig()
    if isinstance(spec, EffectsConfig):
        return spec
    if isinstance(spec, str):
        if spec not in PRESETS:
            raise ValueError(f"unknown effects preset {spec!r}; choose one of {sorted(PRESETS)}")
        return PRESETS[spec]
    if isinstance(spec, dict):
        return params_from_dict(EffectsConfig, spec, where="effects")
    raise ValueError(
        f"effects must be None, a preset name, a dict or an EffectsConfig, got {type(spec).__name__}"
    )
