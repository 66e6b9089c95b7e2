"""What pyproject.toml cannot say: the sub-packages of the mapped schemas/ and services/ directories, and the build
step that generates the MAVLink dialect module into the wheel (services/runtime/mavlink/dialect.py does the work)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

from setuptools import find_namespace_packages, setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
MAPPED = ("schemas", "services")  # installed as rssiloc.schemas, rssiloc.services (pyproject's package-dir)
GENERATED = "rssiloc/services/runtime/_generated"  # in the wheel; the checkout's services/runtime/_generated is never
# packaged (excluded below): what a wheel holds must not depend on whether `make setup` ran before it was built


def packages() -> list[str]:
    """rssiloc and every directory under schemas/ and services/ (schemas/mavlink holds only the XML: listed, as
    setuptools asks of a data directory), but no __pycache__ and not the checkout's _generated."""
    names = ["rssiloc"]
    for top in MAPPED:
        subs = find_namespace_packages(top, exclude=["*__pycache__*", "_generated*", "*._generated", "*._generated.*"])
        names += [f"rssiloc.{top}"] + [f"rssiloc.{top}.{sub}" for sub in subs]
    return names


def dialect() -> ModuleType:
    """services/runtime/mavlink/dialect.py by path: the package is not importable while it is being built."""
    path = HERE / "services" / "runtime" / "mavlink" / "dialect.py"
    spec = importlib.util.spec_from_file_location("_rssiloc_build_dialect", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class BuildPyWithDialect(build_py):
    """build_py, then mavgen on schemas/mavlink/rssiloc.xml into the build tree (an editable install: into the
    checkout's services/runtime/_generated, where the editable finder maps rssiloc.services)."""

    def run(self) -> None:
        super().run()
        out = HERE / "services/runtime/_generated" if self.editable_mode else Path(self.build_lib) / GENERATED
        dialect().build(out)

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        outputs = list(super().get_outputs(include_bytecode))
        if not self.editable_mode:
            out = Path(self.build_lib) / GENERATED
            outputs += [str(out / name) for name in ("__init__.py", "rssiloc_mavlink.py", "rssiloc_mavlink.sha256")]
        return outputs


setup(packages=packages(), cmdclass={"build_py": BuildPyWithDialect})
