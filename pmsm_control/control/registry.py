"""The five controllers of the paper's comparison by name, and their gain files.

``CONTROLLERS`` maps a controller name to its class::

    pi           PICascade    control/pi.py        PI speed loop + PI current loops
    bc_ndo       BCNDO        control/bc_ndo.py    backstepping + nonlinear DO
    ntsmc_do     NTSMCDO      control/ntsmc_do.py  NTSMC + disturbance observer
    bntsmc       BNTSMC       control/bntsmc.py    eqs. (13), (18), no observer
    bntsmc_ftdo  BNTSMCFTDO   control/bntsmc_ftdo.py  eqs. (18), (20), (24)

Classes are imported on first use (iterating or ``in`` imports nothing), so one
broken or missing baseline module does not take the others down with it.

``load_gains_file(path)`` reads config/controllers.yaml: one mapping per gain
section (``ALL_SECTIONS``: shaper, pi, bc_ndo, ntsmc_do, bntsmc, ftdo) into its
dataclass; unknown sections or keys and wrong types raise ConfigError naming the
dotted key. Missing sections and keys keep the defaults (the design rules' 1 ms
gains, docs/design.md; the paper's set is config/gains/paper.yaml).
"""
from __future__ import annotations

import importlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Iterator

from pmsm_control.config_errors import ConfigError, load_yaml_mapping
from pmsm_control.model.params import DriveLimits, MotorParams, dataclass_from_mapping

# name -> (module, class); the order is the paper's (baseline first, proposed last)
_WHERE = {
    'pi': ('pmsm_control.control.pi', 'PICascade'),
    'bc_ndo': ('pmsm_control.control.bc_ndo', 'BCNDO'),
    'ntsmc_do': ('pmsm_control.control.ntsmc_do', 'NTSMCDO'),
    'bntsmc': ('pmsm_control.control.bntsmc', 'BNTSMC'),
    'bntsmc_ftdo': ('pmsm_control.control.bntsmc_ftdo', 'BNTSMCFTDO'),
}


class _LazyClasses(Mapping):
    """Read-only mapping name -> class that imports each class on first access."""

    def __init__(self, where: dict[str, tuple[str, str]]):
        self._where = dict(where)
        self._cache: dict[str, type] = {}

    def __getitem__(self, name: str) -> type:
        if name not in self._cache:
            module, cls = self._where[name]          # KeyError for unknown names
            self._cache[name] = getattr(importlib.import_module(module), cls)
        return self._cache[name]

    def __contains__(self, name: object) -> bool:
        return name in self._where

    def __iter__(self) -> Iterator[str]:
        return iter(self._where)

    def __len__(self) -> int:
        return len(self._where)

    def __repr__(self) -> str:
        return f'CONTROLLERS({", ".join(self._where)})'


CONTROLLERS: Mapping[str, type] = _LazyClasses(_WHERE)

#: gain section -> the controller that defines its dataclass ('shaper': the shaper)
_SECTION_OWNER = {'shaper': None, 'pi': 'pi', 'bc_ndo': 'bc_ndo', 'ntsmc_do': 'ntsmc_do',
                  'bntsmc': 'bntsmc', 'ftdo': 'bntsmc_ftdo'}


class _LazySections(Mapping):
    """Read-only mapping section -> gains dataclass, resolved through CONTROLLERS."""

    def __getitem__(self, section: str) -> type:
        owner = _SECTION_OWNER[section]
        if owner is None:
            from pmsm_control.control.shaper import ShaperGains
            return ShaperGains
        return CONTROLLERS[owner].sections[section]

    def __contains__(self, section: object) -> bool:
        return section in _SECTION_OWNER

    def __iter__(self) -> Iterator[str]:
        return iter(_SECTION_OWNER)

    def __len__(self) -> int:
        return len(_SECTION_OWNER)


#: every section of config/controllers.yaml -> its dataclass
ALL_SECTIONS: Mapping[str, type] = _LazySections()


def controller_class(name: Any) -> type:
    """The class registered as ``name``; ConfigError('controller', ...) if unknown."""
    if not isinstance(name, str) or name not in CONTROLLERS:
        raise ConfigError('controller', f'unknown controller {name!r} (known: {", ".join(CONTROLLERS)})')
    return CONTROLLERS[name]


def make_controller(name: str, gains_by_section: Mapping[str, Any] | None,
                    motor: MotorParams, limits: DriveLimits, Ts: float,
                    delay_compensation: bool | str = False):
    """Build controller ``name`` with its sections taken from ``gains_by_section``.

    ``delay_compensation``: run the one-step predictor (control/delay.py) in front
    of the law, for a drive that applies each command one period late.

    Sections the controller does not use are ignored (pass the whole file);
    missing ones keep the defaults; a plain mapping for a section is read
    like the file's (``{'bntsmc': {'c1': 300.0}}``).
    """
    cls = controller_class(name)
    gains = {}
    for section, gains_cls in cls.sections.items():
        value = (gains_by_section or {}).get(section)
        if isinstance(value, Mapping):
            value = dataclass_from_mapping(gains_cls, value, section)
        if value is not None:
            gains[section] = value
    return cls(gains, motor, limits, Ts, delay_compensation)


def load_gains_file(path: str | Path) -> dict[str, Any]:
    """config/controllers.yaml -> {section: gains dataclass} for every section of ALL_SECTIONS."""
    data = load_yaml_mapping(path)
    for section, values in data.items():
        if section not in ALL_SECTIONS:
            raise ConfigError(str(section), f'unknown section in {path} (known: {", ".join(ALL_SECTIONS)})')
        if values is not None and not isinstance(values, Mapping):
            raise ConfigError(str(section), f'must be a mapping of gains, got {values!r}')
    return {section: dataclass_from_mapping(ALL_SECTIONS[section], data.get(section), section)
            for section in ALL_SECTIONS}
