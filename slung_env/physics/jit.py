"""The compile options of every numba function in the package, in one place.

``JIT``: cached, ``fastmath={"contract"}`` (LLVM may fuse a multiply and an add into one
FMA; no reassociation, so a result does not depend on the batch, the chunking or the
thread count) and numpy's error model (a division by zero gives inf / nan, no exception:
blow-up is caught by the finiteness checks and ends the episode with a reason).

``BORROW``: ``JIT`` without NRT reference counting (numba's ``_nrt`` option), for functions
that only read and write the arrays they are handed. Otherwise numba wraps each array
argument, view (``S[b]``) and tuple of arrays in an atomic incref / decref pair: 16 per
``kernel.derivatives_row`` call on a block, each a locked instruction that drains the store
buffer. The arithmetic, and so every bit, is the same. Rules for a ``BORROW`` function:

* it allocates nothing (numba refuses to compile an allocation without NRT);
* it returns no array: a reference-counting caller would release a reference it was never
  given (numba refuses a view; an argument handed back it lets through);
* it takes no array from a reference-counting call, whose reference it would never release:
  it reads a per-system row as ``X[kernel.ri(X, b)]``, not through ``kernel.row``.

``INNER``: ``BORROW`` without the CPython wrapper, for the equations' helpers that only
compiled code calls (``inner``); ``JIT`` and so every option set also drop the C-callback
(cfunc) wrapper, which nothing here uses. numba builds both wrappers for every function by
default: boxing and unboxing code for each argument and result, lowered and compiled
for each signature, about half the cold compile of the physics. The equations' own code,
and so every bit, is the same.

``INNER`` and ``LINKED`` (``JIT`` for the overloads that only compiled code calls) also
lower into a **linked library** (``LinkedCompiler``): optimised as numba optimises any
library, linked into each caller as numba links any callee, but not emitted as machine
code of its own until something asks for the address of a function it defines (a row job
called by address). numba emits every compiled function, so each layer of the equations
(payload, derivatives, RK4 step, measurement) was emitted once as its own, to be run by
nobody, besides inside its callers: about 1.5 s of the first compile of a block step.

**Calls by address.** ``call_job(address, lo, hi, args)`` calls a row job ``fn(lo, hi,
args)`` through the address of its compiled code (``job_address``, ``job_addresses``)
instead of linking it in. numba links, optimises and emits the whole code of every callee
again inside each compiled caller, so a layer over the physics step (the batch runner, a
parallel or copying entry) costs as much to compile as the step itself, once for every
caller and signature; called by address, the step is compiled once per signature and its
callers compile their own few lines. The machine code that runs, and so every bit, is the
job's own.

``tests/test_borrow.py`` checks that stepping every task leaks no reference and (slow suite,
in a process with an empty numba cache: a caller loaded from the cache compiles none of its
callees) the results of every compiled ``BORROW`` signature.

**The cache.** numba's cache checks only each function's own file, so a cached caller keeps
the code of a callee in another file that has since changed. Every cached function of the
package therefore lives in a cache directory named by a digest of the whole package's
sources (``package_digest``): ``$SLUNG_CACHE_DIR/numba/<digest>`` (default
``~/.cache/slung_env``). An edited or upgraded package compiles afresh; an unchanged one
starts from its cache. A ``NUMBA_CACHE_DIR`` set by the user is left as it is. The
directory is a cache locator of numba's (``_DigestCacheLocator``), not its
``config.CACHE_DIR``, which numba resets from the environment whenever a ``NUMBA_*``
variable changes (``tests/test_cache.py``).
"""

import functools
import hashlib
import os

from numba import njit, typeof, types
from numba._dispatcher import compute_fingerprint
from numba.core import cgutils

try:                                    # newer numba names them without an underscore
    from numba.core.caching import CacheImpl, UserProvidedCacheLocator
except ImportError:                     # pragma: no cover - older numba
    from numba.core.caching import _CacheImpl as CacheImpl
    from numba.core.caching import _UserProvidedCacheLocator as UserProvidedCacheLocator
from numba.core.codegen import JITCodeLibrary, JITCPUCodegen
from numba.core.compiler import Compiler, DefaultPassBuilder
from numba.core.compiler_lock import global_compiler_lock
from numba.core.compiler_machinery import register_pass
from numba.core.registry import CPUDispatcher
from numba.core.typed_passes import NativeLowering
from numba.extending import intrinsic


def _no_module(module):
    return None


class _DeferredEnv:
    """A ``_LinkedLibrary``'s codegen as numba's compiler sees it: the environment of its
    function is set when its module joins the engine (``set_env`` writes into the
    module's global, which is only there from then on)."""

    def __init__(self, library):
        self._library = library

    def __getattr__(self, name):
        return getattr(self._library._codegen, name)

    def set_env(self, env_name, env):
        lib = self._library
        if lib._emitted:
            lib._codegen.set_env(env_name, env)
        else:
            lib._env = env_name, env


class _LinkedLibrary(JITCodeLibrary):
    """The code of a function that only compiled callers call (``INNER``, ``LINKED``): they
    link it in and optimise it with their own, so it is finalised as numba finalises any
    library, but its module joins the execution engine, and is emitted as machine code of
    its own, only when the address of a function it defines is asked for (a row job called
    by address: ``job_address``). Cached as bitcode (numba's 'bitcode' kind: a library
    loaded from it is emitted on loading, as numba's are)."""

    _emitted = False
    _env = None

    @property
    def codegen(self):
        return _DeferredEnv(self)

    def _finalize_final_module(self):
        codegen = self._codegen                 # under numba's compiler lock (finalize)
        codegen._add_module = _no_module        # shadows the method for this call
        try:
            super()._finalize_final_module()
        finally:
            del codegen._add_module

    def _finalize_specific(self):
        pass

    def get_pointer_to_function(self, name):
        with global_compiler_lock:              # the engine is numba's, shared
            self._ensure_finalized()
            if not self._emitted and any(f.name == name and not f.is_declaration
                                         for f in self._final_module.functions):
                self._emitted = True
                self._codegen._add_module(self._final_module)
                super()._finalize_specific()
                if self._env is not None:
                    self._codegen.set_env(*self._env)
            return super().get_pointer_to_function(name)

    def serialize_using_object_code(self):
        self._ensure_finalized()
        return self.name, "bitcode", self._get_module_for_linking().as_bitcode()


@register_pass(mutates_CFG=True, analysis_only=False)
class _LinkedLowering(NativeLowering):
    """numba's lowering into a ``_LinkedLibrary``."""
    _name = "slung_linked_lowering"

    def run_pass(self, state):
        if state.library is None:
            state.library = _LinkedLibrary(state.targetctx.codegen(), state.func_id.func_qualname)
            state.library.enable_object_caching()
        return super().run_pass(state)


class LinkedCompiler(Compiler):
    """numba's nopython pipeline, lowering into a ``_LinkedLibrary``."""

    def define_pipelines(self):
        pm = DefaultPassBuilder.define_nopython_pipeline(self.state)
        pm.passes = [(_LinkedLowering if p is NativeLowering else p, d) for p, d in pm.passes]
        pm.finalize()
        return [pm]


#: The linked pipeline where this numba has the library hooks it overrides (numba's own
#: pipeline otherwise: the same code, emitted once more per layer).
_LINKED_PIPELINE = ({"pipeline_class": LinkedCompiler}
                    if all(hasattr(JITCodeLibrary, a) for a in
                           ("_finalize_final_module", "_finalize_specific",
                            "get_pointer_to_function", "serialize_using_object_code"))
                    and hasattr(JITCPUCodegen, "_add_module") else {})

JIT = dict(cache=True, fastmath={"contract"}, error_model="numpy", no_cfunc_wrapper=True)
BORROW = dict(JIT, _nrt=False)
INNER = dict(BORROW, no_cpython_wrapper=True, **_LINKED_PIPELINE)
LINKED = dict(JIT, no_cpython_wrapper=True, **_LINKED_PIPELINE)


class CompiledOnlyDispatcher(CPUDispatcher):
    """A dispatcher compiled without its CPython wrapper (``INNER``): callable from
    compiled code only. A call from Python raises ``TypeError`` (numba would jump to the
    missing wrapper)."""

    def __call__(self, *args, **kwargs):
        raise TypeError(f"{self.py_func.__qualname__} is compiled without a Python entry "
                        "(jit.INNER): call it from a compiled function")


def _compiled_only(fn, opts: dict):
    disp = njit(**dict(opts, no_cpython_wrapper=True))(fn)
    if isinstance(disp, CPUDispatcher):         # not under NUMBA_DISABLE_JIT
        disp.__class__ = CompiledOnlyDispatcher
    return disp


def inner(fn):
    """``njit(**INNER)``: a ``BORROW`` function that only compiled code calls."""
    return _compiled_only(fn, INNER)


def inner_jit(fn):
    """``JIT`` without the CPython wrapper: a reference-counting function that only
    compiled code calls (e.g. a row job of ``slung_env.batch.run_jobs``, which its compiled
    runner calls)."""
    return _compiled_only(fn, JIT)


#: A job's signature: rows [lo, hi) as int64, then its argument tuple.
_ROWS = (types.int64, types.int64)


@intrinsic
def call_job(typingctx, address, lo, hi, args):
    """``fn(lo, hi, args)`` for the job compiled at ``address`` (``job_address``) with
    numba's calling convention for ``(int64, int64, typeof(args)) -> None``. An exception
    the job raises propagates to the caller."""
    if not isinstance(address, types.Integer):
        return None

    def codegen(context, builder, signature, llargs):
        argtys = (*_ROWS, args)
        fnty = context.call_conv.get_function_type(types.none, argtys)
        fn = builder.inttoptr(llargs[0], fnty.as_pointer())
        lo_, hi_ = (context.cast(builder, v, t, types.int64)
                    for v, t in zip(llargs[1:3], signature.args[1:3]))
        status, _ = context.call_conv.call_function(builder, fn, types.none, argtys,
                                                    (lo_, hi_, llargs[3]))
        with cgutils.if_unlikely(builder, status.is_error):
            context.call_conv.return_status_propagate(builder, status)
        return context.get_dummy_value()

    return types.none(address, lo, hi, args), codegen


def job_address(fn, args: tuple) -> int:
    """The address of ``fn``'s compiled code for ``fn(lo, hi, args)`` (compiled, or loaded
    from the cache, on first use)."""
    sig = (*_ROWS, typeof(args))
    cres = fn.overloads.get(sig)
    if cres is None:
        fn.compile(sig)
        cres = fn.overloads[sig]
    if cres.signature.return_type != types.none:
        raise TypeError(f"a job returns nothing; {fn.py_func.__qualname__} returns "
                        f"{cres.signature.return_type}")
    return cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name)


#: (job functions, argument types' fingerprint) -> the jobs' addresses.
_ADDRESSES: dict = {}


def job_addresses(fns: tuple, args: tuple) -> tuple:
    """``job_address`` of each job ``fns[j](lo, hi, args[j])``, cached by the functions and
    the argument types (numba's type fingerprint: one C call per update)."""
    try:
        key = fns, compute_fingerprint(args)
    except (TypeError, ValueError):          # a type numba fingerprints by typeof only
        key = fns, str(typeof(args))
    addrs = _ADDRESSES.get(key)
    if addrs is None:
        for f in fns:
            if not isinstance(f, CPUDispatcher):
                raise TypeError(f"a job is a compiled numba function, got {f!r}")
        addrs = _ADDRESSES[key] = tuple(job_address(f, a) for f, a in zip(fns, args))
    return addrs


def entry(fn, *args):
    """``fn``'s compiled entry for the types of ``args`` (compiled, or loaded from the cache,
    on first use): called from Python as ``fn`` is, without numba's typing of every
    argument on every call. Only for calls whose arguments keep these types (an array
    changed in place, not swapped for one of another dtype, dimension or writability)."""
    if not isinstance(fn, CPUDispatcher):       # NUMBA_DISABLE_JIT: the Python function
        return fn
    return fn.compile(typeof(args).types)


@functools.lru_cache(maxsize=None)
def package_digest() -> bytes:
    """SHA-1 of every ``slung_env`` source file (names and contents)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    h = hashlib.sha1()
    for dirpath, dirnames, files in sorted(os.walk(root)):
        dirnames.sort()
        for f in sorted(files):
            if f.endswith(".py"):
                with open(os.path.join(dirpath, f), "rb") as fh:
                    h.update(f.encode() + fh.read())
    return h.digest()


def cache_root() -> str:
    """The package's cache directory (``SLUNG_CACHE_DIR``, default ``~/.cache/slung_env``)."""
    return os.environ.get("SLUNG_CACHE_DIR") or os.path.join(os.path.expanduser("~"),
                                                             ".cache", "slung_env")


class _DigestCacheLocator(UserProvidedCacheLocator):
    """numba's locator of a user-provided cache directory, at ``root`` (the package's
    digest directory) whatever ``numba.config.CACHE_DIR`` says later: numba re-reads its
    whole configuration from the environment on the next compile after any ``NUMBA_*``
    variable changes (``agents.training.cli`` sets ``NUMBA_THREADING_LAYER``, a user may
    set ``NUMBA_NUM_THREADS``), which would reset ``CACHE_DIR`` and cache every function
    decorated or compiled afterwards beside its source file instead, where a caller keeps
    stale code of a changed callee."""

    root: str | None = None

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = os.path.join(self.root, self.get_suitable_cache_subpath(py_file))

    @classmethod
    def from_function(cls, py_func, py_file):
        if cls.root is None or os.environ.get("NUMBA_CACHE_DIR"):
            return None
        return super(UserProvidedCacheLocator, cls).from_function(py_func, py_file)


def _versioned_numba_cache() -> None:
    """Cache every numba function in ``cache_root()/numba/<digest>`` (see the module
    docstring; ``_DigestCacheLocator``), from before any function of the package is
    decorated; a directory that cannot be made leaves numba's default (``__pycache__``
    beside each file)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    d = os.path.join(cache_root(), "numba", package_digest().hex()[:16])
    try:
        os.makedirs(d, exist_ok=True)
    except OSError:
        return
    _DigestCacheLocator.root = d
    if _DigestCacheLocator not in CacheImpl._locator_classes:
        CacheImpl._locator_classes.insert(0, _DigestCacheLocator)


_versioned_numba_cache()
