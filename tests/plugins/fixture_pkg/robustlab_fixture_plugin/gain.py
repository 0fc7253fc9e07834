"""``obs_gain``: every reading multiplied by a gain (a sensor with the wrong scale factor)."""

from __future__ import annotations

from pydantic import Field

from robustlab.wrappers.config import PerturbationConfig
from robustlab.wrappers.kernel import Kernel


class ObservationGainConfig(PerturbationConfig):
    """Arguments of ``obs_gain``."""

    gain: float = Field(default=1.0, ge=0.0)
    """The factor every observation is multiplied by, relative (1 is a calibrated sensor)."""


class ObservationGainKernel(Kernel[ObservationGainConfig]):
    """A sensor whose scale factor is off by ``gain`` (``obs_gain``)."""

    name = "obs_gain"
    family = "sensor"
    summary = "every reading multiplied by a gain (a mis-scaled sensor)"
    config_class = ObservationGainConfig
    needs_box_observation = True

    def __init__(self, config, view):
        super().__init__(config, view)
        self.gain = self.per_slot([[c.gain] for c in self.configs])

    def reset_observation(self, batch, mask) -> None:
        batch.obs[mask] *= self.gain[mask]

    def after_step(self, batch, live) -> None:
        batch.obs *= self.gain
