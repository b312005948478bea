"""What the workflow scripts share: a refusal is one line on stderr naming the file and the field, exit 2."""
from __future__ import annotations

import sys
from typing import Callable, NoReturn

from .errors import Error


def fail(prog: str, message: str, code: int = 2) -> NoReturn:
    sys.stderr.write(f"{prog}: {message}\n")
    sys.exit(code)


def run_main(prog: str, main: Callable[[], None]) -> None:
    """main(), with a pilebed.Error turned into `prog: <file>: <field>: expected …` and exit 2."""
    try:
        main()
    except Error as e:
        fail(prog, str(e))
