"""ac2mpc: learning-compensated model predictive control of off-road vehicles on soft soil.

Importing the package registers its gymnasium environments (see :mod:`ac2mpc.envs`).
"""

__version__ = "0.1.0"

try:  # gymnasium is a dependency; registration must never break a plain import
    from ac2mpc import envs as _envs  # noqa: F401
except ImportError:  # pragma: no cover
    pass
