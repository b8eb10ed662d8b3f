"""Rules the code keeps: no private names across packages; compiled code never stale."""

import ast
import os
import tomllib
from pathlib import Path

import citlalli

ROOT = Path(__file__).resolve().parents[1]
#: The folders of the packages (pyproject's package-dir, the one list), by package name.
PACKAGES = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]


def _package_of(module: str) -> str:
    """The top package (of PACKAGES) a dotted module name belongs to."""
    best = ""
    for p in PACKAGES:
        if (module == p or module.startswith(p + ".")) and len(p) > len(best):
            best = p
    return best


def test_no_private_name_is_imported_from_another_package():
    bad = []
    for pkg, folder in PACKAGES.items():
        for f in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(f.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module:
                    other = _package_of(node.module)
                    if other and other != pkg:
                        bad += [
                            f"{f.relative_to(ROOT)}: {node.module}.{a.name}"
                            for a in node.names
                            if a.name.startswith("_")
                        ]
    assert not bad, bad


def test_the_compiled_code_cache_is_keyed_by_every_source(tmp_path):
    a = tmp_path / "pkg"
    (a / "sub").mkdir(parents=True)
    (a / "one.py").write_text("x = 1\n")
    (a / "sub" / "__init__.py").write_text("")
    (a / "sub" / "two.py").write_text("y = 2\n")
    locs = [("pkg", str(a))]
    d0 = citlalli.sources_digest(locs)
    assert citlalli.sources_digest(locs) == d0
    (a / "sub" / "two.py").write_text("y = 3\n")  # a callee in another module changes
    assert citlalli.sources_digest(locs) != d0
    if citlalli.NUMBA_CACHE_DIR is not None:  # not the user's own NUMBA_CACHE_DIR
        # numba's cache folder is named by the installed sources' digest
        assert os.environ["NUMBA_CACHE_DIR"] == citlalli.NUMBA_CACHE_DIR
        assert Path(citlalli.NUMBA_CACHE_DIR).name == citlalli.sources_digest()


def test_the_cache_key_covers_every_package_folder_of_pyproject():
    """In the source tree the digest reads the packages' folders from pyproject.toml: it is
    the digest of exactly those folders, and an edit in any of them changes it."""
    locs = [(name, str(ROOT / folder)) for name, folder in sorted(PACKAGES.items())]
    assert {"citlalli.sim", "citlalli.startracker", "citlalli.scenarios"} <= set(PACKAGES)
    assert citlalli.sources_digest() == citlalli.sources_digest(locs)
    assert citlalli.sources_digest() != citlalli.sources_digest(locs[:-1])
