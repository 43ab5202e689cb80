"""Build the project's FMUs from ``fmu_src/`` with pythonfmu (``ptnsmc build-fmus``).

What the builder adds to a plain ``pythonfmu build`` (DESIGN §11):

* the library (this ``controller`` package) is bundled under a private name
  ``_ptnsmc_<hash>`` derived from its sources, and each FMU script is renamed
  ``<script>_<hash>.py``: two FMUs in one process share one Python interpreter, so
  equal module names would silently run one build's code in another (gotcha 1).
  Both FMUs of one build bundle the identical library under the same name;
* the native guard (fmu_src/native/fmi2_guard.c) becomes the FMU's binary in front of
  pythonfmu's (renamed ``pythonfmu_export.so``): errors reported by the slave return
  fmi2Error with their message (gotcha 4);
* ``resources/python_library.txt`` names the libpython the FMU was built against, which
  the guard loads when the importing process has no Python runtime (gotcha 8);
* get/set and serialize FMU state are enabled (the slaves save their whole state).

Only linux64 binaries are produced: the guard is built with the local C compiler.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path

#: FMU scripts in fmu_src/, by the model identifier they produce.
FMU_SCRIPTS = {"NpsAuvPlant": "npsauv_plant.py", "PtnsmcController": "ptnsmc_controller.py"}
PLATFORM = "linux64"
INNER_LIBRARY = "pythonfmu_export.so"


class BuildError(RuntimeError):
    """The FMUs cannot be built here; the message says what is missing."""


def library_dir() -> Path:
    return Path(__file__).resolve().parents[1]


def sources_dir() -> Path:
    import fmu_src
    return Path(fmu_src.__file__).resolve().parent


def _library_files(root: Path):
    for path in sorted(root.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts and path.suffix in (".py", ".json"):
            yield path


def build_hash() -> str:
    """Hash of everything that goes into an FMU: library, scripts, guard source."""
    h = hashlib.sha256()
    lib = library_dir()
    for path in _library_files(lib):
        h.update(str(path.relative_to(lib)).encode())
        h.update(path.read_bytes())
    src = sources_dir()
    for path in sorted(src.glob("*.py")) + sorted((src / "native").glob("*.c")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:12]


def python_library() -> str:
    """Path of the libpython this interpreter runs on ('' if statically linked)."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        if name and ".so" in name and (Path(libdir) / name).exists():
            return str(Path(libdir) / name)
    return ""


def compile_guard(cache: Path, digest: str) -> Path:
    """Compile the native guard once per source hash (cached)."""
    source = sources_dir() / "native" / "fmi2_guard.c"
    out = cache / f"fmi2_guard-{digest}.so"
    if out.exists():
        return out
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise BuildError("building the FMUs needs a C compiler for their native guard "
                         "(fmu_src/native/fmi2_guard.c); install one, e.g. 'apt-get install gcc'")
    cache.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(f".{os.getpid()}.tmp")
    cmd = [cc, "-O2", "-Wall", "-shared", "-fPIC", "-fvisibility=hidden", "-o", str(tmp),
           str(source), "-ldl", "-lpthread"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"compiling the FMU guard failed ({' '.join(cmd)}):\n{proc.stderr}")
    tmp.replace(out)
    return out


def _rewrite_zip(fmu: Path, model_identifier: str, guard: Path, pylib: str) -> None:
    tmp = fmu.with_suffix(".fmu.tmp")
    binary = f"binaries/{PLATFORM}/{model_identifier}.so"
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if item.filename.startswith("binaries/") and not item.filename.startswith(f"binaries/{PLATFORM}/"):
                continue  # the guard exists for linux64 only; no unguarded binaries
            data = zin.read(item.filename)
            if item.filename == binary:
                zout.writestr(f"binaries/{PLATFORM}/{INNER_LIBRARY}", data)
                continue
            zout.writestr(item, data)
        zout.write(guard, binary)
        zout.writestr("resources/python_library.txt", pylib + "\n")
    tmp.replace(fmu)


def build_fmu(model_identifier: str, out_dir: Path, cache: Path | None = None) -> Path:
    """Build one FMU (``NpsAuvPlant`` or ``PtnsmcController``) into ``out_dir``."""
    from pythonfmu import FmuBuilder

    if model_identifier not in FMU_SCRIPTS:
        raise BuildError(f"unknown FMU {model_identifier!r}; known: {', '.join(FMU_SCRIPTS)}")
    script = sources_dir() / FMU_SCRIPTS[model_identifier]
    if not script.exists():
        raise BuildError(f"FMU source {script} does not exist")
    digest = build_hash()
    cache = cache or Path(tempfile.gettempdir()) / "ptnsmc-build-cache"
    guard = compile_guard(cache, digest)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    libname = f"_ptnsmc_{digest}"
    with tempfile.TemporaryDirectory(prefix="ptnsmc_fmu_") as tmpd:
        tmp = Path(tmpd)
        bundle = tmp / libname
        shutil.copytree(library_dir(), bundle,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        text = script.read_text()
        marker = 'LIBRARY = "controller"'
        if marker not in text:
            raise BuildError(f"{script} lacks the line {marker!r} the builder rewrites")
        tmp_script = tmp / f"{script.stem}_{digest[:8]}.py"
        tmp_script.write_text(text.replace(marker, f'LIBRARY = "{libname}"', 1))
        try:
            fmu = FmuBuilder.build_FMU(tmp_script, dest=out_dir, project_files=[bundle],
                                       canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        finally:
            # The build imported the bundle and the script into this process: forget them,
            # so that later builds and loads see fresh copies.
            for name in [n for n in sys.modules if n == libname or n.startswith(libname + ".")
                         or n == tmp_script.stem]:
                del sys.modules[name]
            if str(tmp) in sys.path:
                sys.path.remove(str(tmp))
    fmu = Path(fmu)
    _rewrite_zip(fmu, model_identifier, guard, python_library())
    return fmu


def build_all(out_dir: Path, names=None) -> list[Path]:
    """Build every FMU of the project (or those named) into ``out_dir``."""
    names = list(names or [n for n, s in FMU_SCRIPTS.items() if (sources_dir() / s).exists()])
    return [build_fmu(n, Path(out_dir)) for n in names]
