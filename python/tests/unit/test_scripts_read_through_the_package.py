"""No workflows/ script opens an HDF5 file or the index itself: the package (python/src/pilebed) is the one reader."""
import ast
import os

from paths import ROOT

FORBIDDEN = {"h5py", "sqlite3", "tables", "netCDF4"}


def private_readers(source, name="<text>"):
    """The lines of a script that import a file reader the package owns: [(line, module)]."""
    out = []
    for node in ast.walk(ast.parse(source, name)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] in FORBIDDEN]
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in FORBIDDEN:
            out.append((node.lineno, node.module))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "__import__" and \
                node.args and isinstance(node.args[0], ast.Constant) and str(node.args[0].value).split(".")[0] in FORBIDDEN:
            out.append((node.lineno, node.args[0].value))
    return out


def scripts():
    for d, _, files in os.walk(os.path.join(ROOT, "workflows")):
        for f in files:
            if f.endswith(".py") or f == "Snakefile":
                yield os.path.join(d, f)


def test_the_check_finds_a_private_reader():
    assert private_readers("import os\nimport h5py\n") == [(2, "h5py")]
    assert private_readers("from sqlite3 import connect\n") == [(1, "sqlite3")]
    assert private_readers("x = __import__('h5py')\n") == [(1, "h5py")]
    assert private_readers("import pilebed\nfrom pilebed import index\n") == []


def test_no_workflow_script_reads_hdf5_or_the_index_itself():
    found = {}
    n = 0
    for path in scripts():
        n += 1
        with open(path, encoding="utf-8") as f:
            text = f.read()
        if path.endswith("Snakefile"):  # Snakemake's rule syntax is not Python: its import lines are
            text = "\n".join(l for l in text.splitlines() if l.startswith(("import ", "from ")))
        hits = private_readers(text, path)
        if hits:
            found[os.path.relpath(path, ROOT)] = hits
    assert n >= 8, "the workflow scripts were not found"
    assert found == {}, f"scripts reading HDF5 or SQLite themselves (use the pilebed package): {found}"
