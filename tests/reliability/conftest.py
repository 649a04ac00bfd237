"""Make the shared helpers importable (pytest runs with --import-mode=importlib: no test dir on sys.path)."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
