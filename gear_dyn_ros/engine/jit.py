"""
The one decorator of every engine kernel: ``njit`` with a cache keyed to the engine source.

numba validates a cached kernel only against its *own* file's time stamp: a kernel in
``rk4.py`` that calls the law in ``law.py`` keeps its old machine code after an edit of
``law.py``, so a user who edits the law would silently run the old physics.
:func:`kernel` therefore caches every engine kernel in a directory named by a hash of all
``*.py`` files of this package and its subpackages (content, not time stamps): any edit of
any engine file selects a fresh, empty directory and so recompiles every kernel.

Where: ``$NUMBA_CACHE_DIR/gear_dyn_ros-<hash>`` when the user sets ``NUMBA_CACHE_DIR``;
else ``__pycache__/numba-<hash>`` beside this file when that is writable (stale siblings
there are removed); else ``<user cache dir>/gear_dyn_ros/numba-<hash>``.  The directory
is set in :data:`numba.config.CACHE_DIR` only while a kernel is being decorated (numba
picks its cache locator at that moment), so other numba users in the process are not
affected.
"""

from contextlib import contextmanager
import functools
import hashlib
import os
from pathlib import Path
import shutil

from numba import config, njit, types

HERE = Path(__file__).resolve().parent


@functools.lru_cache(maxsize=None)
def source_hash():
    """Return a short SHA-256 of the paths and contents of the engine's ``*.py`` files."""
    digest = hashlib.sha256()
    for path in sorted(HERE.rglob('*.py')):
        if '__pycache__' in path.parts:
            continue
        name = path.relative_to(HERE).as_posix()
        digest.update(name.encode() + b'\0' + path.read_bytes() + b'\0')
    return digest.hexdigest()[:16]


def _writable(folder):
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f'.probe-{os.getpid()}'
        probe.write_bytes(b'')
        probe.unlink()
        return True
    except OSError:
        return False


@functools.lru_cache(maxsize=None)
def cache_dir():
    """Return the kernel cache directory for the current engine source (see module doc)."""
    key = source_hash()
    user = os.environ.get('NUMBA_CACHE_DIR')
    if user:
        return str(Path(user) / f'gear_dyn_ros-{key}')
    in_tree = HERE / '__pycache__'
    if _writable(in_tree):
        for stale in in_tree.glob('numba-*'):
            if stale.name != f'numba-{key}':
                shutil.rmtree(stale, ignore_errors=True)
        return str(in_tree / f'numba-{key}')
    base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    return str(base / 'gear_dyn_ros' / f'numba-{key}')


@contextmanager
def _cache_dir_set():
    saved = config.CACHE_DIR
    config.CACHE_DIR = cache_dir()
    try:
        yield
    finally:
        config.CACHE_DIR = saved


def kernel(func=None, *, refcount=True):
    """
    Compile ``func`` with ``numba.njit(cache=True)``, cached under :func:`cache_dir`.

    ``@kernel(refcount=False)`` is for kernels that allocate no array and keep none: they
    only borrow the arrays their caller holds, so numba's reference counting is left out
    (``_nrt=False``).  It costs an atomic increment and decrement per array argument at
    every call that is not inlined, which made the evaluator and the RK4 step about twice
    as slow as their arithmetic.

    A call from one kernel to another is compiled for the argument types without their
    literal values: numba would otherwise compile (and optimize into every caller) one
    specialization per constant passed, e.g. per slot index or True/False flag, which
    multiplied the compile time of the engine.
    """
    if func is None:
        return functools.partial(kernel, refcount=refcount)
    with _cache_dir_set():
        dispatcher = njit(cache=True, _nrt=refcount)(func)
    template = dispatcher.get_call_template

    def get_call_template(args, kws):
        return template(tuple(types.unliteral(a) for a in args),
                        {k: types.unliteral(v) for k, v in kws.items()})

    dispatcher.get_call_template = get_call_template
    return dispatcher
