"""The package's errors: each names the file, the object in it and what was expected.

    Error                 every error of the package (an exception, never printed and swallowed)
    ├── NotFound          a missing file, a run id or a case the index does not hold
    ├── SchemaError       a file of another kind or of a schema version this package does not read
    ├── SealError         a file whose bytes do not match its seal, or an object its content digest
    └── InputError        a value that is not what was expected (a scene field, a row of a case table)
MissingDependency (also an ImportError): an optional module (xarray) that is not installed.
"""
from __future__ import annotations

from typing import Optional


class Error(Exception):
    """path: the file; field: the object in it (an HDF5 path, a table, a key); expected / got: what."""

    def __init__(self, path: str, field: str, expected: str, got: Optional[str] = None) -> None:
        self.path = str(path)
        self.field = field
        self.expected = expected
        self.got = got
        text = f"{self.path}: {field}: expected {expected}"
        if got is not None:
            text += f", got {got}"
        super().__init__(text)


class NotFound(Error):
    pass


class SchemaError(Error):
    pass


class SealError(Error):
    pass


class InputError(Error):
    pass


class MissingDependency(Error, ImportError):
    def __init__(self, module: str, needed_for: str, package: str) -> None:
        Error.__init__(self, module, needed_for, f"the Python module {module} (Debian: {package})", "not installed")
