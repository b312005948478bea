"""The file seal and the content digests of pilebed's HDF5 files, checked as core/io/h5.cpp checks them.

A sealed file begins with a 4 KiB user block holding

    pilebed file seal 1
    size <bytes of the whole file>
    digest xxh64:<16 hex digits over every byte after the block>

and every object a restart reads carries `xxh64`, the digest of what it stores (results_schema/checkpoint.md,
"Content digests"). `check_seal` reads the bytes with plain I/O before HDF5 parses any; on a mismatch the
first damaged object is named by walking the content digests in a child process (HDF5 may crash or loop on
damaged metadata, and there it harms nothing), as the C++ reader does.
"""
from __future__ import annotations

import os
import struct
import subprocess
import sys
from typing import Any, Callable, List, Optional

import numpy as np

from .errors import InputError, SealError

SEAL_BYTES = 4096
SEAL_MAGIC = b"pilebed file seal 1\n"
DIGEST_ATTR = "xxh64"


def _xxhash() -> Any:
    try:
        import xxhash
    except ImportError as e:  # a required dependency (pyproject.toml); Debian: python3-xxhash
        raise ImportError("pilebed needs the Python module xxhash (Debian: python3-xxhash)") from e
    return xxhash


def digest_bytes(data: bytes) -> str:
    """The project's digest format: "xxh64:" and 16 lowercase hex digits of XXH64 (seed 0)."""
    return f"xxh64:{_xxhash().xxh64_intdigest(data, seed=0):016x}"


def digest_file(path: str) -> str:
    """digest_file of core/base/digest.cpp: the digest of every byte of a file (the lineage link)."""
    h = _xxhash().xxh64(seed=0)
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return f"xxh64:{h.intdigest():016x}"


def has_seal(path: str) -> bool:
    with open(path, "rb") as f:
        return f.read(len(SEAL_MAGIC)) == SEAL_MAGIC


def check_seal(path: str, root: str) -> bool:
    """True when the file is sealed and matches its seal; False when it has no seal (the caller decides);
    SealError naming the first damaged object (or "file") when it does not match."""
    with open(path, "rb") as f:
        head = f.read(SEAL_BYTES)
        if not head.startswith(SEAL_MAGIC):
            return False
        text = head[len(SEAL_MAGIC):].split(b"\0", 1)[0].decode("ascii", "replace").split("\n")
        try:
            size = int(text[0].split(" ", 1)[1]) if text[0].startswith("size ") else None
            digest = text[1].split(" ", 1)[1] if len(text) > 1 and text[1].startswith("digest ") else None
        except (IndexError, ValueError):
            size = digest = None
        if size is None or digest is None:
            raise SealError(path, "file seal", 'a seal of the form "size N, digest xxh64:…"',
                            "an unreadable one: the file is damaged")
        actual = os.fstat(f.fileno()).st_size
        got = None
        if actual == size:
            f.seek(SEAL_BYTES)
            h = _xxhash().xxh64(seed=0)
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
            got = f"xxh64:{h.intdigest():016x}"
            if got == digest:
                return True
    where = locate_damage(path, root) or "file"
    if actual != size:
        raise SealError(path, where, f"{size} bytes, as its seal records",
                        f"{actual} bytes: the file was cut short or changed, it is damaged")
    raise SealError(path, where, f"bytes matching the file's seal ({digest})",
                    f"digest {got}: the file is damaged" +
                    (" (HDF5 could not read far enough to name the object)" if where == "file" else ""))


def locate_damage(path: str, root: str) -> Optional[str]:
    """The first object of `root` whose content digest does not match (the root's own first), found in a child
    process given a few seconds (more for a big file); None when it cannot say."""
    try:
        mb = os.path.getsize(path) >> 20
        r = subprocess.run([sys.executable, "-c", "import sys; from pilebed.h5seal import _locate_main; _locate_main()",
                            path, root], capture_output=True, text=True, timeout=3 + mb / 8,
                           env={**os.environ, "PYTHONPATH": os.pathsep.join(
                               [os.path.dirname(os.path.dirname(os.path.abspath(__file__)))] +
                               [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])})
    except (subprocess.TimeoutExpired, OSError):
        return None
    out = r.stdout.strip()
    return out or None


def _locate_main() -> None:
    import h5py
    path, root = sys.argv[1], sys.argv[2]
    try:
        with h5py.File(path, "r") as f:
            if root != "/":
                verify_object(path, f)
            verify_tree(path, f if root == "/" else f[root])
    except SealError as e:
        print(e.field)
    except Exception:  # noqa: BLE001 - HDF5 could not read far enough: nothing to name
        pass


# ---- content digests ----------------------------------------------------------------------------------

def _u64(v: int) -> bytes:
    return struct.pack("<Q", v & 0xFFFFFFFFFFFFFFFF)


def _describe_type(t: Any) -> str:
    import h5py
    c, sz = t.get_class(), t.get_size()
    if c == h5py.h5t.FLOAT:
        return f"float{8 * sz}"
    if c == h5py.h5t.INTEGER:
        return ("uint" if t.get_sign() == h5py.h5t.SGN_NONE else "int") + str(8 * sz)
    if c == h5py.h5t.STRING:
        return "string"
    if c == h5py.h5t.COMPOUND:
        return "compound"
    if c == h5py.h5t.ENUM:
        return "enum"
    return f"HDF5 type class {c}"


def _type_and_shape(t: Any, shape: tuple) -> bytes:
    import h5py
    # H5Tget_order, which h5py's string types do not offer: a fixed-length string's is H5T_ORDER_NONE, a
    # variable-length one's that of its characters as HDF5 stores them (little-endian, as the files are).
    if hasattr(t, "get_order"):
        order = t.get_order()
    else:
        order = h5py.h5t.ORDER_LE if t.is_variable_str() else h5py.h5t.ORDER_NONE
    out = _describe_type(t).encode() + _u64(order + 8)
    if t.get_class() == h5py.h5t.STRING:
        out += _u64(int(bool(t.is_variable_str()))) + _u64(t.get_strpad() + 8) + _u64(t.get_cset() + 8)
    out += _u64(len(shape))
    for v in shape:
        out += _u64(v)
    return out


def _values(path: str, where: str, t: Any, shape: tuple, read: Callable[[np.ndarray, Any], None]) -> bytes:
    import h5py
    n = int(np.prod(shape)) if shape else 1
    if n == 0:
        return b""
    c = t.get_class()
    if c == h5py.h5t.STRING and t.is_variable_str():
        buf = np.empty(shape, dtype=h5py.string_dtype(encoding="utf-8" if t.get_cset() == h5py.h5t.CSET_UTF8 else "ascii"))
        mt = h5py.h5t.py_create(buf.dtype)
        read(buf, mt)
        out = b""
        for v in buf.reshape(-1):
            b = v if isinstance(v, bytes) else (v or "").encode("utf-8", "surrogateescape")
            b = b.split(b"\0", 1)[0]  # as a C string
            out += _u64(len(b)) + b
        return out
    if c not in (h5py.h5t.INTEGER, h5py.h5t.FLOAT, h5py.h5t.STRING):
        raise SealError(path, where, "values of a fixed-size type", _describe_type(t))
    buf = np.empty(shape, dtype=t.dtype)
    read(buf, t)  # the stored type: no conversion, the bytes as they are in the file
    return buf.tobytes()


def _attrs(path: str, obj: Any, opath: str) -> bytes:
    import h5py
    out = b""
    for name in sorted((k for k in obj.attrs.keys() if k != DIGEST_ATTR), key=lambda s: s.encode()):
        a = h5py.h5a.open(obj.id, name.encode())
        t, shape = a.get_type(), a.shape
        where = f"{opath}@{name}"
        out += _u64(len(name.encode())) + name.encode() + _type_and_shape(t, shape)
        out += _values(path, where, t, shape, lambda buf, mt: a.read(buf, mtype=mt))
    return out


def content_digest(path: str, obj: Any) -> str:
    """The digest of what an h5py group or dataset stores (core/io/h5.cpp, Object::content_digest)."""
    import h5py
    h = _xxhash().xxh64(seed=0)
    if isinstance(obj, h5py.Dataset):
        t, shape = obj.id.get_type(), obj.shape
        h.update(b"dataset" + _type_and_shape(t, shape))
        h.update(_values(path, obj.name, t, shape,
                         lambda buf, mt: obj.id.read(h5py.h5s.ALL, h5py.h5s.ALL, buf, mtype=mt)))
    elif isinstance(obj, h5py.Group):
        h.update(b"group")
        for name in sorted(obj.keys(), key=lambda s: s.encode()):
            h.update(_u64(len(name.encode())) + name.encode())
    else:
        raise SealError(path, obj.name, "a group or a dataset", "an HDF5 object of another kind")
    h.update(_attrs(path, obj, obj.name))
    return f"xxh64:{h.intdigest():016x}"


def verify_object(path: str, obj: Any) -> None:
    if DIGEST_ATTR not in obj.attrs:
        raise SealError(path, f"{obj.name}@{DIGEST_ATTR}", f"the content digest of {obj.name}", "none there")
    stored = obj.attrs[DIGEST_ATTR]
    stored = stored.decode() if isinstance(stored, bytes) else str(stored)
    got = content_digest(path, obj)
    if got != stored:
        raise SealError(path, obj.name, f"content with the digest stored beside it ({stored})",
                        f"content with digest {got}: the file is damaged")


def walk_tree(path: str, group: Any, f: Callable[[Any], None], depth: int = 0) -> None:
    """Every object under group, group first, then each member in name order (groups depth first)."""
    import h5py
    if depth > 32:
        raise InputError(path, group.name, "a tree of groups at most 32 deep", "a deeper tree (a cycle?)")
    f(group)
    for name in sorted(group.keys(), key=lambda s: s.encode()):
        o = group[name]
        if isinstance(o, h5py.Group):
            walk_tree(path, o, f, depth + 1)
        else:
            f(o)


def verify_tree(path: str, group: Any) -> None:
    walk_tree(path, group, lambda o: verify_object(path, o))


def tree_names(group: Any) -> List[str]:
    out: List[str] = []
    walk_tree("", group, lambda o: out.append(o.name))
    return out
