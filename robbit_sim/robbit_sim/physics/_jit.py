"""Where numba keeps its compiled-code cache, set before the first `import numba`.

Kernels are compiled with `cache=True`: numba writes the machine code (*.nbi index, *.nbc data)
next to the source in __pycache__/ so the next process start loads it instead of compiling
(seconds). In a read-only install (a Debian package, a container layer, a root-owned venv)
that directory cannot be written; numba would then try its own user-wide fallback, which
depends on the platform. To have one predictable place, a package directory that is not
writable makes the cache go to $XDG_CACHE_HOME/robbit/numba (default ~/.cache/robbit/numba),
unless the user set NUMBA_CACHE_DIR already. Call `configure()` before importing numba.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV = 'NUMBA_CACHE_DIR'


def user_cache_dir() -> Path:
    """$XDG_CACHE_HOME/robbit/numba, or ~/.cache/robbit/numba."""
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'robbit' / 'numba'


def _writable(directory: Path) -> bool:
    """Can a file be created in directory/__pycache__? (Tried, not os.access: root passes
    os.access on a read-only mount.)"""
    import tempfile

    cache = directory / '__pycache__'
    try:
        cache.mkdir(exist_ok=True)
        with tempfile.TemporaryFile(dir=cache):
            pass
    except OSError:
        return False
    return True


def configure(package_dir: str | os.PathLike) -> str | None:
    """Point numba's cache at the user cache if `package_dir` cannot hold it.

    Returns the cache directory chosen ('' = numba's default next to the source, None if the
    user had set NUMBA_CACHE_DIR). Safe to call more than once; also updates numba.config if
    numba was imported already.
    """
    if os.environ.get(ENV):
        return None
    if _writable(Path(package_dir)):
        return ''
    path = user_cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    os.environ[ENV] = str(path)
    import sys

    config = sys.modules.get('numba.core.config')
    if config is not None:
        config.CACHE_DIR = str(path)
    return str(path)
