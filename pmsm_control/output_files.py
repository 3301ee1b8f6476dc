"""Writing a command's output files all at once or not at all (no ROS import).

A report is several files that belong together (a params file, its report, its JSON);
a run that fails halfway must not leave a new report beside an old params file.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from pmsm_control.config_errors import ConfigError


def write_outputs(out: Path, files: dict[str, str],
                  binaries: dict[str, Path] | None = None) -> None:
    """Write ``files`` (name: text) into ``out``, and move ``binaries`` (name: an existing
    file) there: first into a temporary directory beside them, then each moved in with
    os.replace (atomic per file on one file system). ConfigError('--out') if ``out``
    cannot be created."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix='.pmsm-', dir=out))
    except OSError as exc:
        raise ConfigError('--out', f'cannot create {out} ({exc.strerror})') from None
    try:
        for name, text in files.items():
            (tmp / name).write_text(text)
        for name in files:
            os.replace(tmp / name, out / name)
        for name, src in (binaries or {}).items():
            os.replace(src, out / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
