"""Scenes that ship inside the package: ``cellsheet:NAME``.

The reference scene and its ablations and variants are package data under
``cellsheet/scenes/`` (``hexanematic.toml``, ``ablations/kappa0.toml``, ...). A scene names
one as ``extends = "cellsheet:hexanematic"`` or ``extends = "cellsheet:ablations/kappa0"``
(the path below ``cellsheet/scenes`` without ``.toml``), which works from any directory;
``load_scene("cellsheet:hexanematic")`` and ``cellsheet run cellsheet:hexanematic`` load one
directly. The files under ``examples/`` extend them, so both spellings give the same scene.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import SceneError

PREFIX = "cellsheet:"


def scenes_dir() -> Path:
    """The directory of the packaged scenes (a real directory: cellsheet is installed as
    files, not from a zip archive)."""
    root = resources.files("cellsheet") / "scenes"
    if not isinstance(root, Path):  # pragma: no cover - a zipped install
        raise SceneError("the packaged scenes are not files on disk (cellsheet imported from "
                         "an archive); install cellsheet as files")
    return root


def is_packaged(text) -> bool:
    """Whether ``text`` names a packaged scene (``cellsheet:NAME``)."""
    return isinstance(text, str) and text.startswith(PREFIX)


def packaged_names() -> list[str]:
    """Every packaged scene's name, sorted (``ablations/beta0``, ..., ``hexanematic``)."""
    root = scenes_dir()
    return sorted(p.relative_to(root).with_suffix("").as_posix()
                  for p in root.rglob("*.toml") if p.is_file())


def packaged_path(name: str) -> Path:
    """The file of the packaged scene ``name`` (with or without the ``cellsheet:`` prefix and
    the ``.toml`` suffix); a one-line ``SceneError`` listing the names for an unknown one."""
    bare = name[len(PREFIX):] if name.startswith(PREFIX) else name
    bare = bare.strip().removesuffix(".toml")
    names = packaged_names()
    if bare not in names:
        import difflib

        close = difflib.get_close_matches(bare, names, n=1, cutoff=0.6)
        hint = f" (did you mean '{PREFIX}{close[0]}'?)" if close else ""
        raise SceneError(f"no packaged scene '{PREFIX}{bare}'{hint}; packaged scenes: "
                         f"{', '.join(PREFIX + n for n in names)}")
    return scenes_dir() / f"{bare}.toml"


def summary(name: str) -> str:
    """The first comment line of a packaged scene, without its ``#``."""
    for line in packaged_path(name).read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            return line.lstrip("#").strip()
        if line.strip():
            break
    return ""


def scene_file(text) -> Path:
    """A scene argument as a file: ``cellsheet:NAME`` is the packaged scene, anything else a
    path."""
    return packaged_path(text) if is_packaged(str(text)) else Path(text)
