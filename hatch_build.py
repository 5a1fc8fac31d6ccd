"""Package build hook: compiles the C kernels into extension modules and puts the board files and
firmware sources into the wheel.

hatchling runs this for `pip install .`, `pip install -e .` and `python -m build`. The kernels
(`neuroflow_hil/native/<name>.c`, listed in `neuroflow_hil.native.KERNELS`) are compiled by
setuptools' `build_ext`, which knows the interpreter's headers, suffix and flags; a wheel then
carries them and is tagged for this interpreter and platform. An editable install builds them
in place beside their sources, where the package is imported from.

Without a C compiler the build stops with the compiler's message. `NEUROFLOW_HIL_BUILD_NATIVE=0`
builds a pure-Python wheel instead, whose kernels run as the Python code they mirror.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

ROOT = Path(__file__).resolve().parent
NATIVE = ROOT / "neuroflow_hil" / "native"
# Where the wheel keeps what lives beside the package in a checkout.
PACKAGE_DATA = {"boards": ("neuroflow_hil/_boards", "*.toml"),
                "firmware": ("neuroflow_hil/_firmware", "**/*")}
# Never shipped: build outputs of a checkout's own firmware builds.
SKIP_PARTS = {"build", "__pycache__"}


def _native_settings() -> Any:
    """neuroflow_hil/native/__init__.py (standard library only) without importing the package,
    whose dependencies a build environment does not have."""
    spec = importlib.util.spec_from_file_location("_nf_native_settings", NATIVE / "__init__.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build_kernels(out_dir: Path, temp_dir: Path) -> list[Path]:
    """Compile every kernel into `out_dir/neuroflow_hil/native/`; returns the module files."""
    from setuptools import Distribution, Extension

    settings = _native_settings()
    digest = settings.sources_digest(NATIVE)
    depends = [str(p) for p in sorted((*NATIVE.glob("*.c"), *NATIVE.glob("*.h")))]
    extensions = [
        Extension(f"neuroflow_hil.native.{name}", [str(NATIVE / f"{name}.c")],
                  define_macros=[("NF_SOURCE_DIGEST", f'"{digest}"')],
                  extra_compile_args=list(settings.COMPILE_ARGS), libraries=["m"],
                  depends=depends)
        for name in settings.KERNELS
    ]
    dist = Distribution({"name": "neuroflow-hil", "ext_modules": extensions})
    cmd = dist.get_command_obj("build_ext")
    cmd.build_lib = str(out_dir)
    cmd.build_temp = str(temp_dir)
    cmd.ensure_finalized()
    cmd.run()
    return [Path(p) for p in cmd.get_outputs()]


def _data_files() -> dict[str, str]:
    """Board files and firmware sources, from the checkout or the sdist, by wheel path."""
    files = {}
    for folder, (target, pattern) in PACKAGE_DATA.items():
        for path in sorted((ROOT / folder).glob(pattern)):
            rel = path.relative_to(ROOT / folder)
            if path.is_file() and not SKIP_PARTS & set(rel.parts):
                files[str(path)] = f"{target}/{rel.as_posix()}"
    return files


class NativeKernelsHook(BuildHookInterface):
    def initialize(self, version: str, build_data: dict[str, Any]) -> None:
        if self.target_name != "wheel":
            return
        if version != "editable":  # a checkout finds these beside the package
            build_data["force_include"].update(_data_files())
        if os.environ.get("NEUROFLOW_HIL_BUILD_NATIVE", "1").strip().lower() in ("0", "no",
                                                                                  "off", "false"):
            return
        self._temp = Path(tempfile.mkdtemp(prefix="nf-native-"))
        try:
            built = build_kernels(self._temp / "lib", self._temp / "obj")
        except Exception as exc:  # setuptools' CompileError, LinkError, a missing compiler...
            raise RuntimeError(
                f"compiling the C kernels of neuroflow_hil/native failed: {exc}. Install a C "
                "compiler and Python's C headers, or set NEUROFLOW_HIL_BUILD_NATIVE=0 to build "
                "without them (the Python code then runs, with the same results)") from exc
        build_data["pure_python"] = False
        build_data["infer_tag"] = True
        for path in built:
            wheel_path = f"neuroflow_hil/native/{path.name}"
            if version == "editable":
                # imported from the source tree: the modules go beside their sources
                for stale in NATIVE.glob(f"{path.name.split('.')[0]}.*.so"):
                    stale.unlink()
                shutil.copy2(path, NATIVE / path.name)
            else:
                build_data["force_include"][str(path)] = wheel_path

    def finalize(self, version: str, build_data: dict[str, Any], artifact_path: str) -> None:
        temp = getattr(self, "_temp", None)
        if temp is not None:
            shutil.rmtree(temp, ignore_errors=True)
