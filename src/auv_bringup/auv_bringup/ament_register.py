"""Register pip-editable ament_python packages in the ament index of a prefix.

pip's editable installs (PEP 660) drop ``data_files``, so the resource marker,
``share/<pkg>/package.xml`` and the ``lib/<pkg>/<executable>`` layout that
``colcon build`` produces (and that ``ros2 run`` / ``auv run`` look up) are
missing.  This module writes exactly that layout into the venv prefix: the
marker file, a copy of ``package.xml``, one symlink per console script and, for a
package with a ``config/`` folder (auv_bringup), ``share/<pkg>/config`` as a symlink to
it (as ``colcon build --symlink-install`` does: edits in the source tree are seen at once).

Usage: ``python -m auv_bringup.ament_register PREFIX SRC_DIR [SRC_DIR ...]``.
"""

from __future__ import annotations

import shutil
import sys
from importlib import metadata
from pathlib import Path


def register_package(prefix: Path, source_dir: Path) -> list[Path]:
    """Write the ament index entries of one package; return the paths written."""
    name = source_dir.name
    written: list[Path] = []
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / name
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text("")
    written.append(marker)
    share = prefix / "share" / name
    share.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source_dir / "package.xml", share / "package.xml")
    written.append(share / "package.xml")
    config = source_dir / "config"
    if config.is_dir():
        link = share / "config"
        if link.is_symlink() or link.is_file():
            link.unlink()
        elif link.is_dir():
            shutil.rmtree(link)
        link.symlink_to(config, target_is_directory=True)
        written.append(link)
    lib = prefix / "lib" / name
    lib.mkdir(parents=True, exist_ok=True)
    for entry in metadata.distribution(name).entry_points:
        if entry.group != "console_scripts":
            continue
        script = prefix / "bin" / entry.name
        link = lib / entry.name
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(script)
        written.append(link)
    return written


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    prefix = Path(args[0]).resolve()
    for source in args[1:]:
        for path in register_package(prefix, Path(source).resolve()):
            print(f"ament index: {path.relative_to(prefix)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
