"""Which optional extra of the package each optional dependency comes with, and the error that says so.

The core (``gcs simulate``, the model, the config) needs only numpy, numba, pydantic, rich and
pymap3d; the rest comes with an extra of ``pyproject.toml``: ``[live]`` (flying: MAVLink, MAVSDK,
serial radios), ``[operators]`` (the MQTT bridge and the live map), ``[experiments]`` (figures,
statistics, Dask).  Optional modules are imported where they are used, so a command that needs a
missing one fails with ``ModuleNotFoundError``; the command lines turn it into one line naming the
extra to install (:func:`missing_extra`).
"""

from __future__ import annotations

PACKAGE = "gcs-multiscale"
EXTRA_OF = {
    "pymavlink": "live",
    "mavsdk": "live",
    "serial_asyncio_fast": "live",
    "serial": "live",
    "aiomqtt": "operators",
    "aiohttp": "operators",
    "matplotlib": "experiments",
    "scipy": "experiments",
    "dask": "experiments",
    "distributed": "experiments",
    "filterpy": "test",
}


def missing_extra(exc: ModuleNotFoundError) -> str | None:
    """The one-line reason for ``exc`` if the missing module comes with an extra, else None."""
    module = (exc.name or "").partition(".")[0]
    extra = EXTRA_OF.get(module)
    if extra is None:
        return None
    return (f"this command needs {module}, which comes with the optional extra [{extra}]: "
            f"pip install '{PACKAGE}[{extra}]' (every extra: pip install '{PACKAGE}[all]')")
