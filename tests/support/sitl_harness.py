"""ArduPilot's own ArduCopter SITL for the ``sitl`` layer: found, started in a directory of its own, ended by PID.

Where the binaries come from: ``$ARDUPILOT_SITL_DIR`` (a folder of ``arducopter-VERSION/arducopter`` +
``copter.parm``, as ``../shared/sitl/`` is laid out), else ``../shared/sitl`` beside the checkout.  With
none found a test of the layer fails at once saying so and how to point it at a build -- it is never
skipped.

What each instance gets: a free instance number N (a lock file per number, so parallel test workers
never share one, and every port 5760 + 10 N .. checked free), a temporary working directory (it
writes eeprom.bin, logs/ and terrain/ there; the shared folder may be read-only), a defaults file
(the folder's ``copter.parm`` plus the test's lines: SYSID_THISMAV, MAVLink 2 on SERIAL0/1, ...), and
``LD_PRELOAD`` of ``loopback_shim.c`` (compiled once with gcc): the SITL listens on every address
otherwise, and nothing a test opens may listen beyond 127.0.0.1.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SITL_ENV = "ARDUPILOT_SITL_DIR"
VERSIONS = ("4.0.7", "3.5.7")
HOME = (
    47.397742,
    8.545594,
    488.0,
)  # the embedded default field's south-west corner (vehicles/core/live.toml)
FIELD_CENTRE = (47.3993608, 8.5479826)  # 180 m north and east of it: the middle of the 360 m field
FIRST_INSTANCE, LAST_INSTANCE = 60, 199  # above what a developer's own SITLs use (0..), below port 7750
MISSING = (
    "ArduPilot SITL not found: the sitl layer flies ArduCopter's own flight code and needs its binaries. "
    f"Set ${SITL_ENV} to a folder holding arducopter-<version>/arducopter and copter.parm (as ../shared/sitl/ "
    "is laid out; build one with ArduPilot's `./waf configure --board sitl && ./waf copter`)."
)


def sitl_dir() -> Path | None:
    """The folder of SITL builds: ``$ARDUPILOT_SITL_DIR``, else ``../shared/sitl`` beside the checkout."""
    env = os.environ.get(SITL_ENV)
    candidates = [Path(env)] if env else [REPO.parent / "shared" / "sitl", Path("/work/shared/sitl")]
    for c in candidates:
        if any((c / f"arducopter-{v}" / "arducopter").is_file() for v in VERSIONS):
            return c
    return None


def build(version: str) -> tuple[Path, Path]:
    """(binary, copter.parm) of ``version``; fails the test plainly when there is none."""
    root = sitl_dir()
    if root is None:
        pytest.fail(MISSING, pytrace=False)
    folder = root / f"arducopter-{version}"
    binary, parm = folder / "arducopter", folder / "copter.parm"
    if not binary.is_file() or not parm.is_file():
        pytest.fail(
            f"ArduCopter {version} SITL not found in {root} (want {binary} and {parm}). {MISSING}",
            pytrace=False,
        )
    return binary, parm


_SHIM: Path | None = None


def loopback_shim() -> Path:
    """``loopback_shim.c`` compiled once per test process (gcc), in a directory removed at exit."""
    global _SHIM
    if _SHIM is None:
        out = Path(tempfile.mkdtemp(prefix="gcs-sitl-shim-")) / "loopback_shim.so"
        atexit.register(shutil.rmtree, out.parent, True)
        cc = shutil.which("gcc") or shutil.which("cc")
        if cc is None:
            pytest.fail(
                "the sitl layer compiles tests/support/loopback_shim.c (keeps the SITL's sockets on 127.0.0.1) "
                "and found no C compiler: install gcc",
                pytrace=False,
            )
        subprocess.run(
            [
                cc,
                "-shared",
                "-fPIC",
                "-O2",
                "-o",
                str(out),
                str(REPO / "tests" / "support" / "loopback_shim.c"),
                "-ldl",
            ],
            check=True,
            capture_output=True,
            timeout=60,
        )
        _SHIM = out
    return _SHIM


def ports(instance: int) -> dict[str, tuple[str, int]]:
    """Every port instance N opens (SITL_State.cpp / UARTDriver.cpp): SERIAL0..2 TCP, RC input and sim UDP."""
    base = 10 * instance
    return {
        "serial0": ("tcp", 5760 + base),
        "serial1": ("tcp", 5762 + base),
        "serial2": ("tcp", 5763 + base),
        "rc_in": ("udp", 5501 + base),
        "sim_in": ("udp", 5502 + base),
        "fg_view": ("udp", 5503 + base),
        "sim_out": ("udp", 5504 + base),
        "irlock": ("udp", 9005 + base),
    }


def _free(kind: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM if kind == "tcp" else socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@contextlib.contextmanager
def free_instance() -> Iterator[int]:
    """An instance number held for the block: its lock file taken (other workers skip it) and its ports free."""
    locks = Path(tempfile.gettempdir()) / "gcs-sitl-instances"
    locks.mkdir(exist_ok=True)
    for n in range(FIRST_INSTANCE, LAST_INSTANCE + 1):
        fd = os.open(locks / f"{n}.lock", os.O_CREAT | os.O_RDWR, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        if not all(_free(kind, port) for kind, port in ports(n).values()):
            os.close(fd)
            continue
        try:
            yield n
        finally:
            os.close(fd)  # releases the lock
        return
    raise AssertionError(f"no free SITL instance in {FIRST_INSTANCE}..{LAST_INSTANCE}")


@dataclass
class Sitl:
    """One running ArduCopter SITL."""

    version: str
    sysid: int
    instance: int
    workdir: Path
    proc: subprocess.Popen
    speedup: float
    output: Path
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def port(self) -> int:
        """SERIAL0's TCP port on 127.0.0.1 (what QGroundControl or ``gcs serve --tcp`` connect to)."""
        return 5760 + 10 * self.instance

    @property
    def serial1(self) -> int:
        """SERIAL1's TCP port (a companion computer's: ``sim_vehicles camera --tcp``)."""
        return 5762 + 10 * self.instance

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def text(self) -> str:
        return self.output.read_text(errors="replace") if self.output.exists() else ""

    def crashed(self) -> str | None:
        """Why the process died on its own (e.g. "Floating point exception - aborting"), None while it runs."""
        if self.alive:
            return None
        tail = self.text()[-800:]
        return f"ArduCopter {self.version} sysid {self.sysid} exited {self.proc.returncode}: {tail}"

    def stop(self) -> None:
        """SIGTERM, then SIGKILL by PID; idempotent."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


def defaults_file(parm: Path, workdir: Path, lines: dict[str, float]) -> Path:
    out = workdir / "defaults.parm"
    extra = "".join(f"{k} {v:g}\n" for k, v in lines.items())
    out.write_text(parm.read_text().rstrip("\n") + "\n# the test's own\n" + extra)
    return out


def home_of(index: int, spacing_m: float = 5.0) -> str:
    """Homes ``spacing_m`` apart along a line east-west through the field's centre, as ``--home`` wants."""
    import math

    lat, lon = FIELD_CENTRE
    east = (index - 1) * spacing_m
    return f"{lat:.7f},{lon + east / (111_320.0 * math.cos(math.radians(lat))):.7f},{HOME[2]:g},0"


@contextlib.contextmanager
def sitl(
    version: str = "4.0.7",
    sysid: int = 1,
    speedup: float = 1.0,
    home: str | None = None,
    params: dict[str, float] | None = None,
) -> Iterator[Sitl]:
    """One SITL instance for the block (see the module docstring); stopped by PID at the end, whatever happened."""
    binary, parm = build(version)
    shim = loopback_shim()
    with free_instance() as n:
        workdir = Path(tempfile.mkdtemp(prefix=f"sitl-{version}-{sysid}-"))
        # A pack that outlasts the flight: ArduCopter's SITL drains its simulated battery (3300 mAh, about a
        # quarter hour of hover), and the GCS rightly brings a vehicle home before it runs low -- a test of the
        # flight, not of the battery, gets a big one (the battery test sets its own BATT_CAPACITY).
        lines = {
            "SYSID_THISMAV": sysid,
            "SERIAL0_PROTOCOL": 2,
            "SERIAL1_PROTOCOL": 2,
            "BATT_CAPACITY": 100_000,
            **(params or {}),
        }
        defaults = defaults_file(parm, workdir, lines)
        exe = binary
        if not os.access(binary, os.X_OK):  # a read-only folder that lost the run bit: run a copy
            exe = workdir / "arducopter"
            shutil.copy(binary, exe)
            exe.chmod(0o755)
        output = workdir / "sitl.out"
        cmd = [
            str(exe),
            "-S",
            "-I",
            str(n),
            "--model",
            "+",
            "--speedup",
            f"{speedup:g}",
            "--defaults",
            str(defaults),
            "--home",
            home or home_of(sysid),
            "-w",
        ]
        with output.open("wb") as out:
            proc = subprocess.Popen(
                cmd,
                cwd=workdir,
                stdout=out,
                stderr=subprocess.STDOUT,
                env=dict(os.environ, LD_PRELOAD=str(shim)),
                start_new_session=True,
            )
        s = Sitl(version, sysid, n, workdir, proc, speedup, output, dict(lines))
        atexit.register(s.stop)
        kept = False
        try:
            yield s
        except BaseException:  # a failed flight keeps the autopilot's own record: its dataflash logs in logs/
            kept = True
            raise
        finally:
            s.stop()
            if kept:
                print(
                    f"sitl {version} sysid {sysid}: kept {workdir} (dataflash logs in logs/)", file=sys.stderr
                )
            else:
                shutil.rmtree(workdir, ignore_errors=True)


@contextlib.contextmanager
def sitls(
    count: int, version: str = "4.0.7", speedup: float = 1.0, params: dict[str, float] | None = None
) -> Iterator[list[Sitl]]:
    """``count`` instances, sysids 1..count, homes 5 m apart at the field's centre."""
    with contextlib.ExitStack() as stack:
        yield [stack.enter_context(sitl(version, i, speedup, params=params)) for i in range(1, count + 1)]
