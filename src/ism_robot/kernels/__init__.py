"""The compiled layer: rigid-body algorithms on flat model arrays, the control and plant pieces,
their array layouts, the driver that sequences them, and the streaming metrics. Nothing here
imports the rest of the package but its exception types (:mod:`ism_robot.errors`)."""

from . import _cache  # noqa: F401  (before any kernel is compiled: the cache's stamp is the package's)
