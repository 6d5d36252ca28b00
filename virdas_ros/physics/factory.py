"""The engine factory: either implementation of ``virdas_ros.physics.interface.PhysicsEngine`` by name.

Each engine is imported when it is asked for, so choosing the reference engine loads no PyBullet.
"""

from __future__ import annotations

from virdas_ros.core.errors import PhysicsError
from virdas_ros.physics.interface import PhysicsEngine
from virdas_ros.physics.scene_loader import LoadedScene

ENGINES = ("bullet", "reference")


def make_engine(scene: LoadedScene, engine: str = "bullet", **options) -> PhysicsEngine:
    """The engine factory the node uses (kept apart so tests can substitute a fake).

    ``engine``: "bullet" (BulletEngine, virdas_ros.physics.engine) or "reference" (the RK4 reference
    integrator, virdas_ros.physics.reference_engine; scenes without contacts only). ``options`` go to
    the engine's constructor.
    """
    if engine == "bullet":
        from virdas_ros.physics.engine import BulletEngine

        return BulletEngine(scene, **options)
    if engine == "reference":
        from virdas_ros.physics.reference_engine import ReferenceEngine

        return ReferenceEngine(scene, **options)
    raise PhysicsError(f"engine {engine!r}: expected one of {', '.join(ENGINES)}")


__all__ = ("ENGINES", "make_engine")
