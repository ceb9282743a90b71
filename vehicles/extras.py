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
EXTRA_OF: dict[str, str | tuple[str, ...]] = {  # a module that comes with several extras: each of them
    "pymavlink": "live",
    "mavsdk": "live",
    "serial_asyncio_fast": "live",
    "serial": "live",
    "aiomqtt": "operators",
    "aiohttp": "operators",
    "matplotlib": "experiments",
    "scipy": ("live", "experiments"),  # the live separation monitor's k-d tree; the experiments' statistics
    "dask": "experiments",
    "distributed": "experiments",
    "filterpy": "test",
}


def missing_extra(exc: ModuleNotFoundError) -> str | None:
    """The one-line reason for ``exc`` if the missing module comes with an extra, else None."""
    module = (exc.name or "").partition(".")[0]
    extras = EXTRA_OF.get(module)
    if extras is None:
        return None
    extras = (extras,) if isinstance(extras, str) else extras
    which = " or ".join(f"[{e}]" for e in extras)
    return (
        f"this command needs {module}, which comes with the optional extra {which}: "
        f"pip install '{PACKAGE}[{extras[0]}]' (every extra: pip install '{PACKAGE}[all]')"
    )
