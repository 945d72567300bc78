"""The YAML configs shipped with ehagym, installed as the data package ``ehagym.configs``.

The repository keeps them in the top-level ``configs/`` folder; the wheel installs that folder as
``ehagym/configs`` (``pyproject.toml``: ``package-dir``), and the code reads them with
:mod:`importlib.resources`, so a non-editable install works from any folder:

* ``paper.yaml``: Table I of the paper and every modelling assumption (the nominal plant);
* ``controllers/*.yaml``: the default config of each named controller;
* ``rl/*.yaml``: training configs of ``ehagym train``.

A user's own config file is given by its path wherever a shipped one is accepted.

>>> from ehagym.configs import config_file
>>> config_file("paper.yaml").name
'paper.yaml'
"""

from __future__ import annotations

from importlib.resources import files
from importlib.resources.abc import Traversable

__all__ = ["ROOT", "config_file"]

#: The shipped config folder (a :class:`pathlib.Path` for an installed or editable package).
ROOT: Traversable = files(__name__)


def config_file(*parts: str) -> Traversable:
    """Return the shipped config file ``parts`` (e.g. ``config_file("controllers", "pi.yaml")``).

    Raises
    ------
    FileNotFoundError
        If no such file ships with the package (the files of its folder are listed).
    """
    folder = ROOT.joinpath(*parts[:-1]) if len(parts) > 1 else ROOT
    res = folder / parts[-1]
    if not res.is_file():
        names = sorted(p.name for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []
        raise FileNotFoundError(f"no shipped config {'/'.join(parts)!r}; {'/'.join(parts[:-1]) or '.'} "
                                f"holds {names}")
    return res
