"""Packaging: every sub-package is shipped, nothing installs a generic top-level name, and the
plain libraries stay free of transport imports."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]


def test_every_package_folder_is_listed() -> None:
    dirs = SETUPTOOLS["package-dir"]
    listed = set(SETUPTOOLS["packages"])
    for pkg, folder in dirs.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            name = ".".join([pkg, *rel.parts])
            assert name in listed, f"{name} ({init.parent}) is not in [tool.setuptools].packages"


def test_only_the_telesdm_namespace_is_installed() -> None:
    assert all(p == "telesdm" or p.startswith("telesdm.") for p in SETUPTOOLS["packages"])
    assert not (ROOT / "telesdm").exists(), "a top-level telesdm/ folder shadows the package"


def test_every_data_file_is_shipped() -> None:
    """Each file of a ``data/`` folder is matched by the package-data of a listed package."""
    data, listed = SETUPTOOLS["package-data"], set(SETUPTOOLS["packages"])
    for pkg, folder in SETUPTOOLS["package-dir"].items():
        for path in (ROOT / folder / "data").glob("*"):
            if path.name == "README.md":
                continue
            name = f"{pkg}.data"
            assert name in listed, f"{name} ({path.parent}) is not in [tool.setuptools].packages"
            patterns = data.get(name, [])
            assert any(path.match(pat) for pat in patterns), f"{path} is not in {name}'s data"
    assert (ROOT / "kinematics" / "data" / "pa10_6c.urdf").is_file()
    assert (ROOT / "protocol" / "data" / "scene.toml").is_file()


@pytest.mark.parametrize("module", ["telesdm.kinematics", "telesdm.memory.sdm"])
def test_plain_libraries_import_no_transport(module: str) -> None:
    code = (
        f"import sys, {module}; "
        "bad = [m for m in ('zenoh', 'msgpack') if m in sys.modules]; "
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"{module} imports {out.stdout.strip()}"


def test_dependency_ranges_are_bounded() -> None:
    deps = PYPROJECT["project"]["dependencies"]
    for extra in PYPROJECT["project"]["optional-dependencies"].values():
        deps = [*deps, *(d for d in extra if not d.startswith("telesdm"))]
    for dep in deps:
        assert "<" in dep, f"{dep} has no upper bound"
