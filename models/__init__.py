"""MuJoCo models shipped with citlalli (package data)."""

from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent


def model_path(name: str = "cubesat.xml") -> Path:
    """Path of a shipped model file, e.g. ``model_path("cubesat.xml")``."""
    path = MODELS_DIR / name
    if not path.is_file():
        available = sorted(p.name for p in MODELS_DIR.glob("*.xml"))
        raise FileNotFoundError(f"no model {name!r} in {MODELS_DIR}; available: {available}")
    return path
