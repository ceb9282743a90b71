"""The project's MAVLink dialect: ardupilotmega.xml (common.xml and ArduPilot's own messages, e.g. the
legacy fence's FENCE_POINT) plus upstream's TARGET_RELATIVE (id 511).

Why a dialect of our own: pymavlink 2.4.x bundles no message for "target id, position and
uncertainty measured by my own sensor"; upstream MAVLink has one, TARGET_RELATIVE, in
development.xml only.  ``gcs_multiscale.xml`` (beside this file) includes ardupilotmega.xml and defines
that message with upstream's exact fields, types and order, so it stays wire-compatible.

Why generated on first use: generated code is never committed.  :func:`load` runs pymavlink's
own ``mavgen`` once into a cache directory outside the source tree (keyed by a hash of the XML and
the pymavlink version, so an edit or an upgrade regenerates) and imports the result.  Generation is
atomic (a temporary directory renamed into place), so several processes starting together --
an emulator and a GCS in the same test -- never see a half-written module.
``python -m vehicles.mavlink.dialect`` runs the same step ahead of time and prints the module's path.

Both the emulator and the GCS use the module returned by :func:`load`: a MAVLink 2 codec
(``module.MAVLink``) that also parses MAVLink 1 frames.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import marshal
import os
import shutil
import sys
import tempfile
import threading
from pathlib import Path
from types import CodeType, ModuleType

DIALECT_NAME = "gcs_multiscale"
XML_PATH = Path(__file__).resolve().parent / f"{DIALECT_NAME}.xml"
INCLUDES = (
    "minimal.xml",
    "standard.xml",
    "common.xml",
    "uAvionix.xml",
    "icarous.xml",
    "loweheiser.xml",
    "cubepilot.xml",
    "csAirLink.xml",
    "ardupilotmega.xml",
)  # what ardupilotmega.xml pulls in, innermost first
MODULE_NAME = f"vehicles.mavlink.dialect._generated_{DIALECT_NAME}"
CACHE_ENV = "GCS_MULTISCALE_CACHE"

_lock = threading.Lock()
_module: ModuleType | None = None


class DialectError(RuntimeError):
    """The dialect could not be generated or imported; the message says what and where."""


def _pymavlink_defs() -> tuple[Path, str]:
    import pymavlink
    from pymavlink.dialects import v20

    try:
        from importlib.metadata import version

        ver = version("pymavlink")
    except Exception:  # noqa: BLE001 - pragma: no cover - metadata missing in odd installs
        ver = getattr(pymavlink, "__version__", "unknown")
    return Path(v20.__file__).resolve().parent, ver


def cache_root() -> Path:
    """Where generated dialects live: ``$GCS_MULTISCALE_CACHE``, else the user's cache directory."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "gcs-multiscale" / "dialect"


def cache_key() -> str:
    """Hash of everything the generated code depends on: our XML, the included XMLs, pymavlink."""
    defs, ver = _pymavlink_defs()
    h = hashlib.sha256(XML_PATH.read_bytes())
    for name in INCLUDES:
        h.update((defs / name).read_bytes())
    h.update(ver.encode())
    return h.hexdigest()[:16]


def _generate(target: Path) -> None:
    """Run mavgen into a fresh temporary directory beside ``target``, then rename it into place."""
    from pymavlink.generator import mavgen

    defs, _ = _pymavlink_defs()
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".gen-", dir=target.parent))
    try:
        for name in INCLUDES:
            shutil.copyfile(defs / name, tmp / name)
        shutil.copyfile(XML_PATH, tmp / XML_PATH.name)
        opts = mavgen.Opts(
            str(tmp / f"{DIALECT_NAME}.py"), wire_protocol="2.0", language="Python3", validate=True
        )
        chatter = io.StringIO()  # mavgen prints progress; keep it unless generation fails
        try:
            with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
                ok = mavgen.mavgen(opts, [str(tmp / XML_PATH.name)])
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - mavgen exits on schema errors; say why instead
            raise DialectError(f"mavgen failed on {XML_PATH}: {exc}\n{chatter.getvalue().strip()}") from None
        if not ok or not (tmp / f"{DIALECT_NAME}.py").exists():
            raise DialectError(f"mavgen failed on {XML_PATH}:\n{chatter.getvalue().strip()}")
        try:
            os.rename(tmp, target)
        except OSError:
            if not (target / f"{DIALECT_NAME}.py").exists():  # lost a race only if the winner finished
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def module_path() -> Path:
    """Path of the generated Python module, generating it first if needed."""
    target = cache_root() / cache_key()
    path = target / f"{DIALECT_NAME}.py"
    if not path.exists():
        try:
            _generate(target)
        except OSError as exc:
            raise DialectError(f"cannot generate the MAVLink dialect into {target}: {exc}") from None
    return path


def load() -> ModuleType:
    """The generated MAVLink 2 module of the project dialect (generated on first use, then cached)."""
    global _module
    with _lock:
        if _module is None:
            path = module_path()
            spec = importlib.util.spec_from_file_location(MODULE_NAME, path)
            if spec is None or spec.loader is None:
                raise DialectError(f"cannot import the generated dialect {path}")
            mod = importlib.util.module_from_spec(spec)
            sys.modules[MODULE_NAME] = mod
            exec(_code(path), mod.__dict__)  # noqa: S102 -- our own generated module, as exec_module would
            _module = mod
        return _module


def _code(path: Path) -> CodeType:
    """The generated module's code object, compiled once and kept beside it in the cache directory.

    Why not leave it to importlib: with ``PYTHONDONTWRITEBYTECODE`` set (as on our CI machines) every
    process compiled the 1.7 MB module again -- 0.35 s of each ``gcs``/``sim_vehicles`` start-up.  The
    cache directory is ours (outside the source tree, keyed by what the code depends on), so the code
    is kept there whatever that setting says, written atomically; unreadable or stale, it is compiled.
    """
    cached = path.with_name(f"{path.stem}.{sys.implementation.cache_tag}.code")
    source = path.read_bytes()
    stamp = importlib.util.MAGIC_NUMBER + hashlib.sha256(source).digest()
    with contextlib.suppress(OSError, ValueError, EOFError, TypeError):
        blob = cached.read_bytes()
        if blob.startswith(stamp):
            return marshal.loads(blob[len(stamp) :])
    code = compile(source, str(path), "exec")
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".code-")
        with os.fdopen(fd, "wb") as f:
            f.write(stamp + marshal.dumps(code))
        os.replace(tmp, cached)
    except OSError:  # a read-only cache: compiled each time, as before
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    return code
