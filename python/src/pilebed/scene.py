"""Scene files as the stages read them (core/model/scene.cpp): a scene may say "extends": a base scale's name
("paper": workflows/scales/paper.json, or $PILEBED_SCALES/paper.json) or a path relative to its own folder, and
give only what changes; its keys are merged over the base's (objects key by key, any other value replaces the
base's). The stages record the digest of the resolved scene."""
from __future__ import annotations

import os
import re
from typing import Any, Dict, List, Optional, Tuple

from .errors import InputError, NotFound
from .jsonread import loads

_SCALE_NAME = re.compile(r"[A-Za-z0-9_-]+")


def scales_dir() -> str:
    env = os.environ.get("PILEBED_SCALES")
    if env:
        return env
    return os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "workflows", "scales"))


def _read(path: str, named_by: Optional[str]) -> Any:
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        if named_by is None:
            raise NotFound(path, "file", "a readable scene file (JSON)", "no such file") from None
        raise InputError(named_by, "extends", "a base scene that can be read", f"no readable file {path}") from None
    return loads(text, path)


def _merge_over(base: Dict[str, Any], over: Dict[str, Any]) -> None:
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            _merge_over(base[k], v)
        else:
            base[k] = v


def _resolve(j: Any, path: str, chain: List[str]) -> Any:
    if not isinstance(j, dict) or "extends" not in j:
        return j
    name = j["extends"]
    if not isinstance(name, str) or not name:
        raise InputError(path, "extends", 'a base scale\'s name (e.g. "paper") or a path to a scene file', repr(name))
    is_name = bool(_SCALE_NAME.fullmatch(name))
    base = (os.path.join(scales_dir(), name + ".json") if is_name
            else name if os.path.isabs(name) else os.path.join(os.path.dirname(path), name))
    key = os.path.realpath(base)
    if key in chain:
        raise InputError(path, "extends", "a chain of base scenes without a loop", f'"{name}" again')
    chain.append(key)
    if len(chain) > 17:
        raise InputError(path, "extends", "at most 16 base scenes in a chain", "more")
    if not os.path.isfile(base):
        raise InputError(path, "extends",
                         f"a base scale's name: a scene {name}.json in {scales_dir()}" if is_name
                         else "a path to a scene file (relative to this file's folder)", f'"{name}": no file {base}')
    resolved = _resolve(_read(base, path), base, chain)
    if not isinstance(resolved, dict):
        raise InputError(base, "scene", "a JSON object")
    rest = {k: v for k, v in j.items() if k != "extends"}
    _merge_over(resolved, rest)
    return resolved


def resolve(path: str) -> Tuple[Dict[str, Any], List[str]]:
    """(the scene with every "extends" resolved, the files it was read from: the scene first, then its bases)."""
    j = _read(path, None)
    if not isinstance(j, dict):
        raise InputError(path, "scene", "a JSON object", type(j).__name__)
    chain = [os.path.realpath(path)]
    out = _resolve(j, path, chain)
    return out, chain


def load(path: str) -> Dict[str, Any]:
    """The resolved scene (as written, defaults not filled in: the index's parameters hold the values a run used)."""
    return resolve(path)[0]


def files(path: str) -> List[str]:
    """The scene file and every base it extends (what a stage's stamp depends on)."""
    return resolve(path)[1]
