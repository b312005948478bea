"""Paths shared by the package's tests: the checkout, its build folder (PILEBED_BINARY_DIR, as CTest sets it)."""
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "python", "src"))
BUILD = os.environ.get("PILEBED_BINARY_DIR", os.path.join(ROOT, "build"))
PYTHON = "/usr/bin/python3"
