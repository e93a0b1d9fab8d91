"""Where the networks are: the ones shipped with the package, and one lookup for a name.

``afep_sumo/nets/`` in an installed wheel (package data, pyproject's ``package-dir``), else the
repository's ``sumo_nets/`` (a source tree or an editable install, where the package data is
the source tree's folder).
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parents[1]


def _nets_dir() -> Path:
    installed = _PACKAGE_DIR / "nets"
    if (installed / "ring.net.xml").is_file():
        return installed
    return _PACKAGE_DIR.parent / "sumo_nets"


#: Where ``network = "ring"`` is looked up: the networks shipped with the package.
NETS_DIR = _nets_dir()


def find_network(name: str, base_dir: Path | None = None) -> Path | None:
    """The network file ``name`` names, or None: in this order ``NETS_DIR/<name>.net.xml``,
    ``NETS_DIR/<name>``, ``base_dir/<name>`` (a scenario file's directory) and ``name`` as a
    path (relative to the working directory)."""
    candidates = [NETS_DIR / f"{name}.net.xml", NETS_DIR / name]
    if base_dir is not None:
        candidates.append(base_dir / name)
    candidates.append(Path(name))
    for candidate in candidates:
        if candidate.is_file():
            return candidate.resolve()
    return None
