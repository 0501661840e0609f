"""The registered experiments, one module per part; importing this package fills
:data:`learn2drive.report.registry.REGISTRY` in report order. Each module imports its part only
inside the run functions, so a part that has not landed makes its experiments unsupported, not the
registry unimportable."""

from learn2drive.report.experiments import sim, speed, terrain, features, camera  # noqa: F401, I001  (report order)
