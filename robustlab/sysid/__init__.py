"""System identification: excite a plant, fit the sim's parameters, write the identified model."""

from robustlab.sysid.excitation import Episode, ExcitationConfig, collect, prbs
from robustlab.sysid.identify import (
    DEFAULT_FIELDS,
    IdentificationResult,
    default_model,
    identify,
    load_identified,
    write_identified,
)

__all__ = [
    "DEFAULT_FIELDS",
    "Episode",
    "ExcitationConfig",
    "IdentificationResult",
    "collect",
    "default_model",
    "identify",
    "load_identified",
    "prbs",
    "write_identified",
]
