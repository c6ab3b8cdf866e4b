"""Compile CasADi functions to shared libraries with the C compiler, with a cache.

:func:`compiled` generates C code for a function, compiles it once with
``cc -O2`` into a cache directory keyed by the code's hash, and loads it with
``casadi.external``.  Without a compiler (or when compilation fails) the
function is returned as it is and runs in CasADi's virtual machine.

The cache cannot poison a run: every library is stored with a SHA-256
checksum beside it (``<lib>.so.sha256``), and before a cached library is
loaded the checksum, the owner (the current user) and the permissions (not
group- or world-writable, for the library, its checksum and the cache folder;
no symbolic links) are checked.  A library that fails any check (truncated,
overwritten, planted) is removed and compiled again, with a one-line warning
on stderr; a cache folder that is not safe is not used at all (the functions
then run in CasADi's virtual machine, also with a warning).  The checksum only proves that the
bytes match the file beside them; each library also carries its full cache key compiled into it
(``idkit_cache_key()``), read back by loading a private copy before the library is used, so a
library swapped with another one (checksums recomputed) is caught and rebuilt.  Processes that
fill the same entry at once take an ``flock`` on ``<lib>.so.lock`` around the check, the compile
and the store, so none removes or replaces an entry another is loading (no warning, one compile).
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import shutil
import stat
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterator

import casadi as ca
import numpy as np

from idkit.interrupts import run_child_group

__all__ = ["compiler_available", "cache_dir", "compiled", "ParallelMap", "parallel_map", "cached_library_from_sources",
           "discard_cached"]


def compiler_available() -> str | None:
    """Path of a C compiler (``$CC``, cc, gcc or clang), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def cache_dir() -> Path:
    """Directory of compiled libraries (``$IDKIT_CACHE`` or ``~/.cache/idkit``)."""
    root = os.environ.get("IDKIT_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "idkit")
    p = Path(root)
    p.mkdir(parents=True, exist_ok=True, mode=0o755)
    return p


@functools.lru_cache(maxsize=64)
def _warn(message: str) -> None:
    """One line on stderr, once per message and process."""
    print(f"idkit: warning: {message}", file=sys.stderr, flush=True)


def _unsafe(path: Path, what: str) -> str | None:
    """Why ``path`` may not be trusted (a link, another owner, group/world-writable), or None."""
    try:
        st = os.lstat(path)
    except OSError as exc:
        return f"{what} cannot be read ({exc.strerror})"
    if stat.S_ISLNK(st.st_mode):
        return f"{what} is a symbolic link"
    if what in ("library", "its checksum file") and not stat.S_ISREG(st.st_mode):
        return f"{what} is not a regular file"
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return f"{what} is owned by uid {st.st_uid}, not by the current user"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"{what} is writable by group or others (mode {stat.S_IMODE(st.st_mode):o})"
    return None


def _usable_cache() -> Path | None:
    """The cache folder when it is safe to load from, else None (with a warning)."""
    try:
        d = cache_dir()
    except (OSError, ValueError) as exc:  # $IDKIT_CACHE at a file, below a file, in /proc, unwritable
        root = os.environ.get("IDKIT_CACHE") or "~/.cache/idkit"
        why = getattr(exc, "strerror", None) or str(exc)
        _warn(f"cache folder {root} cannot be used ({why}); not using the compile cache "
              "(running in CasADi's virtual machine)")
        return None
    if not d.is_dir():
        _warn(f"cache folder {d} is not a folder; not using the compile cache (running in CasADi's virtual machine)")
        return None
    problem = _unsafe(d, f"cache folder {d}")
    if problem:
        _warn(f"{problem}; not using the compile cache (running in CasADi's virtual machine)")
        return None
    return d


def _compiler_env(folder: str | Path) -> dict[str, str]:
    """The environment of a compiler run: its own temporaries (``cc*.s``) go into ``folder``.

    ``folder`` is the build's temporary directory, removed on any exit (also Ctrl-C and
    SIGTERM, when the interrupted compiler cannot remove its files itself).
    """
    return {**os.environ, "TMPDIR": str(folder)}


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _sidecar(lib: Path) -> Path:
    return lib.with_name(lib.name + ".sha256")


#: Name of the function every cached library exports: it returns the full key the library was built for.
_KEY_SYMBOL = "idkit_cache_key"


def _key_source(key: str) -> str:
    """C source of :data:`_KEY_SYMBOL`, compiled into each library so that it proves what it is at load."""
    return f'const char* {_KEY_SYMBOL}(void) {{ return "{key}"; }}\n'


def _compiled_key(lib: Path) -> str | None:
    """The key compiled into ``lib``, read by loading a private copy of it (None: no key, or it does not load).

    A copy under a fresh name is loaded, so that this process never holds a handle on the cache
    path itself (the dynamic loader would hand it out again after the entry is rebuilt).
    """
    import ctypes

    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp, "check.so")
        try:
            shutil.copyfile(lib, copy)
            fn = getattr(ctypes.CDLL(str(copy)), _KEY_SYMBOL)
        except (OSError, AttributeError):
            return None
        fn.restype = ctypes.c_char_p
        try:
            return (fn() or b"").decode("ascii", "replace")
        except (OSError, ValueError):  # pragma: no cover - a symbol of that name that is not the function
            return None


@contextlib.contextmanager
def _entry_lock(lib: Path) -> Iterator[None]:
    """An exclusive ``flock`` on ``<lib>.lock`` while an entry is checked, compiled and stored.

    Processes filling the same entry wait for each other instead of removing, replacing or
    loading an entry another is writing (the warnings of issue 21); the kernel drops the lock of
    a process that ends however it ends.
    """
    import fcntl

    try:
        fd = os.open(lib.with_name(lib.name + ".lock"), os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
    except OSError:
        yield  # a cache that refuses lock files: no serialisation, the checks still hold
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _load_cached(lib: Path, key: str) -> bool:
    """Whether the cached ``lib`` may be loaded: present, safe, matching its checksum and proving its key.

    The key is compiled into the library (:data:`_KEY_SYMBOL`) and read back by loading it, so
    a library swapped with another one (checksums recomputed) is caught.  A library that exists
    but fails a check is removed (with its checksum) so that it is compiled again, and a one-line
    warning says why.
    """
    if not os.path.lexists(lib):
        return False
    side = _sidecar(lib)
    if not os.path.lexists(side):  # never stored by idkit (or stored before checksums): build it again, quietly
        problem: str | None = "has no checksum"
    else:
        problem = _unsafe(lib, "library") or _unsafe(side, "its checksum file")
    if problem is None:
        try:
            recorded = side.read_text(encoding="ascii").split()[0]
        except (OSError, UnicodeDecodeError, IndexError):
            recorded = ""
        if recorded != _digest(lib):
            problem = "does not match its recorded checksum (truncated or overwritten)"
    if problem is None:
        found = _compiled_key(lib)
        if found != key:
            problem = ("is not the function it is cached for (its compiled-in key is "
                       f"{(found or 'missing')[:12]}..., expected {key[:12]}...)")
    if problem is None:
        return True
    if not _remove_entries(lib, side):  # e.g. a non-empty folder planted in its place: the callers see it is
        # still there (_blocked) and run in the virtual machine
        _warn(f"cached library {lib.name}: {problem} and cannot be removed; running in CasADi's virtual machine")
    elif problem != "has no checksum":
        _warn(f"cached library {lib.name}: {problem}; compiling it again")
    return False


def _blocked(lib: Path) -> bool:
    """Whether an entry that could not be removed still sits at ``lib`` or its checksum."""
    return os.path.lexists(lib) or os.path.lexists(_sidecar(lib))


def _remove_entries(*paths: Path) -> bool:
    """Remove cache entries (a file, or an empty folder planted in its place); whether all are gone."""
    for f in paths:
        try:
            if f.is_dir() and not f.is_symlink():
                os.rmdir(f)
            else:
                os.unlink(f)
        except FileNotFoundError:
            pass
        except OSError:
            pass
    return not any(os.path.lexists(f) for f in paths)


def discard_cached(lib: str | Path, why: str) -> None:
    """A cached library that passed its checks but does not load: warn once and remove it (and its checksum).

    Parameters
    ----------
    lib : str or Path
        The cached ``.so``.
    why : str
        The loader's message (shortened to one line).
    """
    lib = Path(lib)
    _warn(f"cannot load cached library {lib.name} ({' '.join(str(why).split())[:120]}); removed, running in "
          "CasADi's virtual machine (compiled again next run)")
    _remove_entries(lib, _sidecar(lib))


def _store_or_none(built: Path, lib: Path) -> bool:
    """Store a built library in the cache (under :func:`_entry_lock`); False (with a warning) when refused."""
    if not _remove_entries(lib, _sidecar(lib)):
        _warn(f"cached library {lib.name}: an entry that is not a file is in its place; "
              "running in CasADi's virtual machine")
        return False
    try:
        _store_cached(built, lib)
    except OSError as exc:
        _warn(f"cannot store {lib.name} in the compile cache ({exc.strerror or exc}); "
              "running in CasADi's virtual machine")
        return False
    return True


def _store_cached(built: Path, lib: Path) -> None:
    """Copy a freshly built library into the cache with its checksum (each by a rename)."""
    part = lib.with_name(f"{lib.name}.{os.getpid()}.part")
    side_part = lib.with_name(f"{lib.name}.sha256.{os.getpid()}.part")
    try:
        shutil.copyfile(built, part)
        os.chmod(part, 0o755)
        side_part.write_text(f"{_digest(part)}  {lib.name}\n", encoding="ascii")
        os.chmod(side_part, 0o644)
        os.replace(part, lib)
        os.replace(side_part, _sidecar(lib))
    finally:
        for f in (part, side_part):
            if f.exists():
                f.unlink()


def _cached_library(fn: ca.Function, tag: str, flags: tuple[str, ...], *, header: bool = False,
                    extra_sources: dict[str, str] | None = None, extra_flags: tuple[str, ...] = ()
                    ) -> tuple[Path | None, bool]:
    """Generate C for ``fn`` (plus ``extra_sources``), compile it once into the cache.

    Returns ``(library path or None when compilation failed, cache hit)``; the cache key
    is the hash of the code, the flags and CasADi's version.
    """
    cc = compiler_available()
    assert cc is not None
    name = fn.name()
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            fn.generate(f"{name}.c", {"with_header": header})
        finally:
            os.chdir(cwd)
        sources = [f"{name}.c"]
        for fname, text in (extra_sources or {}).items():
            Path(tmp, fname).write_text(text)
            sources.append(fname)
        code = b"".join(Path(tmp, f).read_bytes() for f in sources)
        all_flags = (*flags, *extra_flags)
        key = hashlib.sha256(code + " ".join(all_flags).encode() + ca.__version__.encode()).hexdigest()
        folder = _usable_cache()
        if folder is None:
            return None, False
        lib = folder / f"{name}{tag}_{key[:24]}.so"
        Path(tmp, "idkit_key.c").write_text(_key_source(key))
        with _entry_lock(lib):
            if _load_cached(lib, key):
                return lib, True
            if _blocked(lib):
                return None, False
            out = Path(tmp, "lib.so")
            proc = run_child_group([cc, *all_flags, "-shared", "-fPIC", "-o", str(out), *sources, "idkit_key.c",
                                    "-lm"], cwd=tmp, env=_compiler_env(tmp))
            if proc.returncode != 0 or not _store_or_none(out, lib):
                return None, False
    return lib, False


def compiled(fn: ca.Function, *, flags: tuple[str, ...] = ("-O2",)) -> tuple[ca.Function, dict[str, float | bool]]:
    """Compile ``fn`` and return ``(function, info)``.

    ``info`` has ``compiled`` (bool), ``compile_s`` (seconds spent generating
    and compiling; about 0 on a cache hit) and ``cache_hit``.
    """
    if compiler_available() is None:
        return fn, {"compiled": False, "compile_s": 0.0, "cache_hit": False}
    t0 = time.perf_counter()
    lib, hit = _cached_library(fn, "", flags)
    if lib is None:
        return fn, {"compiled": False, "compile_s": time.perf_counter() - t0, "cache_hit": False}
    try:
        ext = ca.external(fn.name(), str(lib))
    except (RuntimeError, OSError) as exc:  # a library that passed its checks but does not load
        discard_cached(lib, str(exc))
        return fn, {"compiled": False, "compile_s": time.perf_counter() - t0, "cache_hit": False}
    return ext, {"compiled": True, "compile_s": time.perf_counter() - t0, "cache_hit": hit}


_PAR_TEMPLATE = r"""
#include <stdlib.h>
#include "{name}.h"

/* Evaluate {name} on ns column samples in parallel; returns 0 on success. */
int {name}_par(int ns, int nthreads, const double* const* ins, double* const* outs,
               const long long* in_stride, const long long* out_stride) {{
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  {name}_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  int failed = 0;
  #pragma omp parallel num_threads(nthreads)
  {{
    const casadi_real** arg = malloc(sizeof(casadi_real*) * (sz_arg > {n_in} ? sz_arg : {n_in}));
    casadi_real** res = malloc(sizeof(casadi_real*) * (sz_res > {n_out} ? sz_res : {n_out}));
    casadi_int* iw = malloc(sizeof(casadi_int) * (sz_iw > 0 ? sz_iw : 1));
    casadi_real* w = malloc(sizeof(casadi_real) * (sz_w > 0 ? sz_w : 1));
    #pragma omp for schedule(dynamic)
    for (int i = 0; i < ns; ++i) {{
      for (int j = 0; j < {n_in}; ++j) arg[j] = ins[j] + i * in_stride[j];
      for (int j = 0; j < {n_out}; ++j) res[j] = outs[j] + i * out_stride[j];
      if ({name}(arg, res, iw, w, 0)) {{
        #pragma omp atomic write
        failed = 1;
      }}
    }}
    free(arg); free(res); free(iw); free(w);
  }}
  return failed;
}}
"""


class ParallelMap:
    """``fn`` evaluated on many samples by compiled C code with OpenMP threads.

    Each input and output of ``fn`` must be dense; sample ``i`` reads column block ``i``
    of each input (width = the input's column count) and writes column block ``i`` of
    each output.  Calls release the GIL (ctypes), so both cores are used.

    Parameters
    ----------
    fn : casadi.Function
        The function to map (e.g. a block of closed-loop steps).
    lib : str
        Path of the compiled shared library holding ``<name>`` and ``<name>_par``.
    threads : int
        OpenMP threads.
    """

    def __init__(self, fn: ca.Function, lib: str, threads: int) -> None:
        import ctypes

        self.fn = fn
        self.threads = int(threads)
        self._lib = ctypes.CDLL(lib)
        self._f = getattr(self._lib, f"{fn.name()}_par")
        self._f.restype = ctypes.c_int
        self._ct = ctypes

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """Evaluate on ``ns`` samples; each argument has ``ns`` column blocks."""
        ct = self._ct
        fn = self.fn
        ins = []
        ns = None
        for j, a in enumerate(args):
            a = np.asfortranarray(a, dtype=float)
            r, c = fn.size1_in(j), fn.size2_in(j)
            k = a.shape[1] // c if a.ndim == 2 else 1
            if a.shape[0] != r or a.shape[1] != k * c:
                raise ValueError(f"input {j}: expected {r} x {c} * ns, got {a.shape}")
            ns = k if ns is None else ns
            if k != ns:
                raise ValueError("inputs disagree on the number of samples")
            ins.append(a)
        assert ns is not None
        outs = [np.empty((fn.size1_out(j), fn.size2_out(j) * ns), order="F") for j in range(fn.n_out())]
        in_ptr = (ct.POINTER(ct.c_double) * len(ins))(*[a.ctypes.data_as(ct.POINTER(ct.c_double)) for a in ins])
        out_ptr = (ct.POINTER(ct.c_double) * len(outs))(*[o.ctypes.data_as(ct.POINTER(ct.c_double)) for o in outs])
        in_st = (ct.c_longlong * len(ins))(*[fn.size1_in(j) * fn.size2_in(j) for j in range(len(ins))])
        out_st = (ct.c_longlong * len(outs))(*[fn.size1_out(j) * fn.size2_out(j) for j in range(len(outs))])
        if self._f(ct.c_int(ns), ct.c_int(self.threads), in_ptr, out_ptr, in_st, out_st):
            raise RuntimeError(f"{fn.name()} failed on a sample")
        return outs


def parallel_map(fn: ca.Function, threads: int = 2, *, flags: tuple[str, ...] = ("-O2",)) -> "ParallelMap | None":
    """Compile ``fn`` with an OpenMP sample loop; None without a compiler or OpenMP.

    Parameters
    ----------
    fn : casadi.Function
        Function with dense inputs and outputs.
    threads : int
        Number of OpenMP threads.
    flags : tuple of str
        Optimisation flags for the C compiler.
    """
    if compiler_available() is None:
        return None
    name = fn.name()
    par = _PAR_TEMPLATE.format(name=name, n_in=fn.n_in(), n_out=fn.n_out())
    lib, _ = _cached_library(fn, "_par", flags, header=True, extra_sources={f"{name}_par.c": par},
                             extra_flags=("-fopenmp",))
    if lib is None:
        return None
    try:
        return ParallelMap(fn, str(lib), threads)
    except (OSError, AttributeError) as exc:  # checks passed but it does not load (e.g. invalid ELF header)
        discard_cached(lib, str(exc))
        return None


def cached_library_from_sources(stem: str, key_material: bytes, write_sources: "Callable[[Path], list[str]]",
                                flags: tuple[str, ...] = ("-O2",), *, optional_flags: tuple[str, ...] = ()
                                ) -> tuple[Path | None, bool]:
    """A shared library built from generated sources, cached under a key of its inputs.

    Unlike :func:`compiled`, no code is generated on a cache hit: the key is the hash of
    ``key_material`` (e.g. serialized CasADi functions and a driver template), the flags, the
    compiler and CasADi's version, and ``write_sources(folder)`` is only called on a miss.

    Parameters
    ----------
    stem : str
        File name stem of the library in :func:`cache_dir`.
    key_material : bytes
        Everything the sources are generated from.
    write_sources : callable
        ``write_sources(folder) -> [file names to compile]``; writes the sources into ``folder``.
    flags : tuple of str
        Compiler flags.
    optional_flags : tuple of str
        Flags tried first and dropped when the compiler rejects them (e.g. ``-fopenmp``).

    Returns
    -------
    (Path or None, bool)
        The library (None without a compiler or when compilation failed) and whether it came
        from the cache.
    """
    cc = compiler_available()
    if cc is None:
        return None, False
    key = hashlib.sha256(key_material + repr((flags, optional_flags, cc, ca.__version__)).encode()).hexdigest()
    folder = _usable_cache()
    if folder is None:
        return None, False
    lib = folder / f"{stem}_{key[:24]}.so"
    with _entry_lock(lib):
        return _fill_from_sources(lib, key, cc, write_sources, flags, optional_flags)


def _fill_from_sources(lib: Path, key: str, cc: str, write_sources: "Callable[[Path], list[str]]",
                       flags: tuple[str, ...], optional_flags: tuple[str, ...]) -> tuple[Path | None, bool]:
    """The checked cached ``lib``, or the sources compiled and stored there (called under :func:`_entry_lock`)."""
    if _load_cached(lib, key):
        return lib, True
    if _blocked(lib):
        return None, False
    with tempfile.TemporaryDirectory() as tmp:
        sources = [*write_sources(Path(tmp)), "idkit_key.c"]
        Path(tmp, "idkit_key.c").write_text(_key_source(key))
        out = Path(tmp, "lib.so")
        for extra in ((optional_flags, ()) if optional_flags else ((),)):
            proc = run_child_group([cc, *flags, *extra, "-shared", "-fPIC", "-o", str(out), *sources, "-lm"],
                                   cwd=tmp, env=_compiler_env(tmp))
            if proc.returncode == 0:
                break
        else:
            return None, False
        if not _store_or_none(out, lib):
            return None, False
    return lib, False
