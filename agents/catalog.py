"""The named controllers ``agents`` contributes to ehagym's registry.

``pyproject.toml`` declares each object below under the entry-point group ``ehagym.controllers``
(:mod:`ehagym.registry`); each builds :func:`agents.base.make_controller` with the name's default
config file, whose content enters the result cache key.
"""

from __future__ import annotations

from functools import partial

from agents.base import CONFIG_DIR, REGISTRY, make_controller
from ehagym.registry import ControllerFactory

__all__ = [
    "blf_dsc",
    "blf_dsc_bench",
    "blf_dsc_paper",
    "blf_dsc_plain",
    "pi",
    "pi_tuned",
    "qlf_dob",
    "qlf_dob_matched",
    "qlf_dob_paper",
    "qlf_dob_plain",
]


def _factory(name: str) -> ControllerFactory:
    entry = REGISTRY[name]
    return ControllerFactory(partial(make_controller, name), files=(CONFIG_DIR / entry.config_file,),
                             doc=entry.doc)


pi = _factory("pi")
pi_tuned = _factory("pi_tuned")
qlf_dob = _factory("qlf_dob")
qlf_dob_plain = _factory("qlf_dob_plain")
qlf_dob_paper = _factory("qlf_dob_paper")
qlf_dob_matched = _factory("qlf_dob_matched")
blf_dsc = _factory("blf_dsc")
blf_dsc_plain = _factory("blf_dsc_plain")
blf_dsc_paper = _factory("blf_dsc_paper")
blf_dsc_bench = _factory("blf_dsc_bench")
