"""numba's on-disk cache of a compiled function, made to depend on the modules it calls into.

numba keys a cached function on its own source file only: a function calling compiled functions
of another module would load, after that module changed, machine code built from its old source.
``depends_on`` adds the sources of those modules to the key, so that a change in any of them
compiles the function anew.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from types import ModuleType


def depends_on(dispatchers, *modules: ModuleType) -> None:
    """Key the cache of each of ``dispatchers`` (``@njit(cache=True)`` functions not yet called) also
    on the source of ``modules``."""
    digest = hashlib.sha256(b"".join(Path(str(module.__file__)).read_bytes() for module in modules)).hexdigest()
    for dispatcher in dispatchers:
        cache = dispatcher._cache  # numba's FunctionCache (numba 0.61): its index key is the cache entry's name
        own_key = cache._index_key

        def key(signature, codegen, own_key=own_key):
            return (*own_key(signature, codegen), digest)
        cache._index_key = key
