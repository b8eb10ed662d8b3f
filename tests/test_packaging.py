"""Every Python package in the tree is installed, with its data files (a plain `pip install .`
must not miss a subpackage or a scenario)."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_directory_is_listed_in_pyproject():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    mapping = cfg["package-dir"]
    found = set()
    for pkg, folder in mapping.items():
        base = ROOT / folder
        for init in base.rglob("__init__.py"):
            rel = init.parent.relative_to(base)
            name = pkg if str(rel) == "." else pkg + "." + ".".join(rel.parts)
            found.add(name)
    assert found <= listed, f"not installed: {sorted(found - listed)}"


def test_data_files_are_package_data():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    data = cfg["package-data"]
    assert "*.xml" in data["citlalli.models"] and "*.toml" in data["citlalli.scenarios"]
    assert list((ROOT / "scenarios").glob("*.toml")) and (ROOT / "models" / "cubesat.xml").is_file()
