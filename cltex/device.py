"""The device layer: everything between NumPy arrays and the kernels, in one place.

Every technique (noise, bump, shade, envmap, raster, render) moves data through these
calls and no others:

- ``enqueue(rt, kernel, args, size, group)``: set a kernel's arguments and launch it over
  *exactly* ``size`` work-items (1-D, 2-D or 3-D). The kernels carry no bounds checks (an
  early ``return`` stops PoCL's vectoriser), so axis 0 runs as a multiple of ``group``
  (work-groups ``(group, 1, ...)``) plus a tail launch at an offset. Argument setting and
  enqueueing happen under ``rt.lock``.
- Host memory: ``host_array`` / ``aligned_empty`` give page-aligned arrays (a CPU device
  uses them in place for ``CL_MEM_USE_HOST_PTR`` buffers instead of copying); results are
  recycled once dead. ``host_buffer`` wraps an array without a copy, ``read_back`` makes
  the array current after the kernels that wrote it, ``host_result`` does both for a new
  result, ``map_for_write`` maps a device buffer for the host to fill (``Runtime.from_device``
  copies a device buffer into a new host array).
- ``scratch(rt)``: a pool of device buffers reused across calls (fresh buffers cost page
  faults on first touch).
- ``check_memory(rt, name, what, nbytes, largest)``: a call whose buffers would not fit the
  device's per-buffer limit or the memory budget fails at once, naming the argument and
  the bytes it would need, before any memory is spent.
- ``cached(rt, obj, kind, make)``: device data derived from a host object, keyed by the
  object's identity, kept while the object lives and among the most recently used (one
  eviction rule for all: ``CACHE_ENTRIES`` entries and ``CACHE_FRACTION`` of the device's
  memory); ``release(obj)`` drops an object's entries at once.

Thread safety, the one rule: a ``Runtime``'s kernel objects are shared, so every
``clSetKernelArg`` + enqueue pair runs under that runtime's ``rt.lock`` (``enqueue`` takes
it). Buffers are per call; the caches and pools have locks of their own. So any API call
may run from several threads at once on one runtime.
"""

from __future__ import annotations

import mmap
import os
import threading
import weakref
from collections import OrderedDict

import numpy as np

from .errors import InputError
from .runtime import Runtime

PAGE = 4096
SCRATCH_BYTES = 2 << 30          # device bytes kept pooled per runtime by ``scratch``
HOST_POOL_BYTES = 1 << 30        # host bytes of dead results kept for reuse
HOST_POOL_PER_SIZE = 2           # dead arrays kept per size (a call's input and output)
MAPPED_MIN_BYTES = 1 << 20       # smaller host arrays come from np.empty (an mmap costs ~9 us)
HUGE = 1 << 21                   # a transparent huge page (x86-64, arm64 with 4 kB pages)
HUGE_MIN_BYTES = 4 << 20         # host arrays from this size on huge pages (``_huge_mapping``)
CACHE_ENTRIES = 64               # identity-cache entries per runtime (a render keeps ~12
                                 # for its whole run and makes ~30 more on 3 threads: at 16
                                 # a band's G-buffer could go before its shading, uploaded
                                 # again by deinterleave) ...
CACHE_FRACTION = 0.25            # ... and at most this share of the device's memory

_LOCK = threading.RLock()        # guards the module's pools and caches (not the queue)


# Launches ---------------------------------------------------------------------------
def enqueue(rt: Runtime, kernel, args, size, group: int = 16) -> None:
    """Set ``kernel``'s arguments to ``args`` (None: leave them as set) and launch it over
    exactly ``size`` work-items (an int or a tuple): axis 0 as a multiple of ``group`` with
    local size (group, 1, ...), then the remainder as a tail at an offset (local size left
    to the driver). Under ``rt.lock``: two threads never interleave arguments of one kernel."""
    import pyopencl as cl

    size = (int(size),) if np.isscalar(size) else tuple(int(s) for s in size)
    n0, rest = size[0], size[1:]
    if n0 <= 0 or any(s <= 0 for s in rest):
        return
    main = n0 // group * group
    with rt.lock:
        if args is not None:
            kernel.set_args(*args)
        if main:
            cl.enqueue_nd_range_kernel(rt.queue, kernel, (main, *rest), (group, *(1,) * len(rest)))
        if n0 > main:
            cl.enqueue_nd_range_kernel(rt.queue, kernel, (n0 - main, *rest), None,
                                       global_work_offset=(main, *(0,) * len(rest)))


# Memory budget ----------------------------------------------------------------------
BUDGET_FRACTION = 0.8            # of the smaller of host and device memory, by default


def _bytes(text: str) -> int:
    units = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}
    t = text.strip().upper().removesuffix("B").removesuffix("I")
    unit = t[-1:] if t[-1:] in units and not t[-1:].isdigit() else ""
    try:
        return int(float(t[:len(t) - len(unit)]) * units[unit])
    except ValueError:
        raise InputError(f"CLTEX_MEMORY_BUDGET: expected bytes such as 8G or 512M, "
                         f"got {text!r}") from None


def memory_budget(rt: Runtime) -> int:
    """Bytes one call may use: ``CLTEX_MEMORY_BUDGET`` (e.g. "8G", "512M") if set, else
    BUDGET_FRACTION of the smaller of the host's physical memory and the device's."""
    env = os.environ.get("CLTEX_MEMORY_BUDGET")
    if env:
        return _bytes(env)
    try:
        host = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        host = rt.device.global_mem_size
    return int(BUDGET_FRACTION * min(host, rt.device.global_mem_size))


def _size(n: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{int(n)} bytes"


def check_memory(rt: Runtime, name: str, what: str, nbytes: float,
                 largest: float | None = None) -> None:
    """InputError now, before memory is spent, if a call needs more than ``memory_budget``
    (``nbytes`` in all) or one buffer larger than the device allows (``largest``, default
    ``nbytes``): ``size: 60000 x 60000 normal map needs 43.2 GB; this device allows 8.59 GB
    per buffer``. ``name`` is the argument at fault, ``what`` says what it makes."""
    largest = nbytes if largest is None else largest
    limit = rt.device.max_mem_alloc_size
    if largest > limit:
        raise InputError(f"{name}: {what} needs a buffer of {_size(largest)}; this device "
                         f"allows {_size(limit)} per buffer")
    budget = memory_budget(rt)
    if nbytes > budget:
        raise InputError(f"{name}: {what} needs about {_size(nbytes)}; the memory budget is "
                         f"{_size(budget)} (set CLTEX_MEMORY_BUDGET to change it)")


# Host memory ------------------------------------------------------------------------
_HOST_FREE: dict = {}            # nbytes -> [mmap] of results whose arrays have died


def _recycle(mm, nbytes):
    """Keep up to HOST_POOL_PER_SIZE dead arrays' memory per size (enough for
    ``img = render(...)`` in a loop, whose previous image dies when the call returns, and for
    calls that take two arrays of one size), HOST_POOL_BYTES in all."""
    with _LOCK:
        lst = _HOST_FREE.setdefault(nbytes, [])
        total = sum(size * len(v) for size, v in _HOST_FREE.items())
        if len(lst) < HOST_POOL_PER_SIZE and total + nbytes <= HOST_POOL_BYTES:
            lst.append(mm)


def host_array(nbytes: int) -> np.ndarray:
    """A page-aligned writable uint8 array of ``nbytes``.

    Fresh memory costs page faults when first written (this machine: 0.25 ms per MB with
    MAP_POPULATE, 0.6 ms per MB when the two OpenCL threads fault pages one at a time): so
    anonymous memory mapped with MAP_POPULATE, recycled once every array viewing it has
    died (a ``weakref.finalize``; see ``_recycle`` for what is kept). Arrays under
    MAPPED_MIN_BYTES come from ``np.empty``, aligned by an offset (cheaper than an mmap)."""
    nbytes = max(int(nbytes), 1)
    if nbytes < MAPPED_MIN_BYTES:
        return _aligned_small(nbytes)
    with _LOCK:
        lst = _HOST_FREE.get(nbytes)
        mm = lst.pop() if lst else None
    if mm is None:
        try:
            mm = _huge_mapping(nbytes) if nbytes >= HUGE_MIN_BYTES else None
            if mm is None:
                flags = mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | getattr(mmap, "MAP_POPULATE", 0)
                mm = mmap.mmap(-1, nbytes, flags=flags)
        except (AttributeError, OSError, ValueError):
            return _aligned_small(nbytes)
    off = (-np.frombuffer(mm, np.uint8, 1).ctypes.data) % HUGE if len(mm) > nbytes else 0
    # made by frombuffer itself (not sliced from a larger view): every view of it keeps
    # this array alive, so the memory is recycled only when the last one dies
    arr = np.frombuffer(mm, np.uint8, nbytes, offset=off)
    weakref.finalize(arr, _recycle, mm, nbytes).atexit = False
    return arr


def _huge_mapping(nbytes: int):
    """Anonymous memory for ``nbytes`` starting on a 2 MB boundary, asked to be backed by
    transparent huge pages (MADV_HUGEPAGE): a 25 MB array faults 13 pages when first
    written, not 6400 (1.3-1.7 ms here against 3.3-4.6 ms for MAP_POPULATE's 4 kB pages),
    and the kernels that read it need 13 TLB entries. Not populated ahead
    (MADV_POPULATE_WRITE): in a process that has forked (``cltex render``'s child) its
    first call took 35 ms here, the same pages touched 1.7 ms. None where the system does
    not offer it (the caller maps 4 kB pages as before)."""
    advise = getattr(mmap.mmap, "madvise", None)
    huge = getattr(mmap, "MADV_HUGEPAGE", None)
    if advise is None or huge is None:
        return None
    mm = mmap.mmap(-1, nbytes + HUGE, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    try:
        mm.madvise(huge)
    except OSError:
        mm.close()
        return None
    return mm


def _aligned_small(nbytes: int) -> np.ndarray:
    raw = np.empty(nbytes + PAGE, np.uint8)
    off = (-raw.ctypes.data) % PAGE
    return raw[off:off + nbytes]


def aligned_empty(shape, dtype=np.float32) -> np.ndarray:
    """``np.empty(shape, dtype)`` on page-aligned memory from ``host_array``."""
    dtype = np.dtype(dtype)
    shape = (int(shape),) if np.isscalar(shape) else tuple(int(s) for s in shape)
    count = int(np.prod(shape, dtype=np.int64))
    return host_array(count * dtype.itemsize)[:count * dtype.itemsize].view(dtype).reshape(shape)


def host_buffer(rt: Runtime, array: np.ndarray, write: bool = False):
    """A buffer over ``array``'s own memory (CL_MEM_USE_HOST_PTR): zero-copy on a CPU
    device for page-aligned arrays, a copy at creation (and at ``read_back``) on others.
    ``array`` must be C-contiguous and stay alive while the queue uses the buffer."""
    import pyopencl as cl

    mf = cl.mem_flags
    flags = (mf.WRITE_ONLY if write else mf.READ_ONLY) | mf.USE_HOST_PTR
    if array.size == 0:
        return cl.Buffer(rt.context, flags & ~mf.USE_HOST_PTR, size=max(array.dtype.itemsize, 1))
    return cl.Buffer(rt.context, flags, hostbuf=array)


def read_back(rt: Runtime, buf, array: np.ndarray) -> np.ndarray:
    """Make ``array`` (the host memory of ``host_buffer(rt, array, write=True)``) current
    after the kernels that write ``buf``: a map and unmap (no copy on a CPU device), the
    queue drained. Returns ``array``."""
    read_back_all(rt, [(buf, array)])
    return array


def read_back_all(rt: Runtime, pairs) -> None:
    """``read_back`` of several (buffer, array) pairs with one wait: every map enqueued,
    the queue drained once, the arrays made current (no copy on a CPU device), the maps
    released and the queue drained again (a resolve's 8 channels: 2 waits, not 16)."""
    import pyopencl as cl

    maps = []
    try:
        for buf, array in pairs:
            if array.size:
                flat = array.reshape(-1)
                view, _ = cl.enqueue_map_buffer(rt.queue, buf, cl.map_flags.READ, 0,
                                                flat.shape, array.dtype, is_blocking=False)
                maps.append((view, flat))
        rt.queue.finish()
        for view, flat in maps:
            if view.ctypes.data != flat.ctypes.data:      # a device with its own memory
                flat[:] = view
    finally:
        for view, _ in maps:
            view.base.release(rt.queue)
        rt.queue.finish()


def host_result(rt: Runtime, shape, dtype):
    """(array, buffer, finish) for a kernel result written straight into a new page-aligned
    host array (``aligned_empty`` + ``host_buffer``). Enqueue kernels on ``buffer``, then
    call ``finish()``: it reads back (``read_back``) and returns the array."""
    arr = aligned_empty(shape, dtype)
    buf = host_buffer(rt, arr, write=True)
    return arr, buf, lambda: read_back(rt, buf, arr)


def map_for_write(rt: Runtime, buf, count: int, dtype):
    """Map ``count`` values of device buffer ``buf`` for writing (zero copy on a CPU
    device): returns (array, release); call ``release()`` once written."""
    import pyopencl as cl

    arr, _ = cl.enqueue_map_buffer(rt.queue, buf, cl.map_flags.WRITE_INVALIDATE_REGION, 0,
                                   (int(count),), dtype)
    return arr, lambda: arr.base.release(rt.queue)


# Scratch buffers ---------------------------------------------------------------------
class Scratch:
    """Device buffers reused across calls, one pool per runtime: a fresh buffer costs page
    faults on first touch (a 48 MB buffer: ~10 ms here). ``take`` hands out a free buffer
    of exactly that size (or a new one), ``give`` returns buffers the queue is done with.
    At most SCRATCH_BYTES stay pooled (the oldest sizes go first)."""

    def __init__(self, rt: Runtime):
        self._rt = weakref.ref(rt)
        self._free: "OrderedDict[int, list]" = OrderedDict()
        self._lock = threading.Lock()

    def take(self, nbytes: int):
        nbytes = max(int(nbytes), 1)
        with self._lock:
            lst = self._free.get(nbytes)
            if lst:
                return lst.pop()
        return self._rt().empty(nbytes)

    def give(self, *bufs) -> None:
        with self._lock:
            for buf in bufs:
                self._free.setdefault(buf.size, []).append(buf)
                self._free.move_to_end(buf.size)
            total = sum(b.size for lst in self._free.values() for b in lst)
            while total > SCRATCH_BYTES and self._free:
                size, lst = next(iter(self._free.items()))
                total -= size * len(lst)
                del self._free[size]


def scratch(rt: Runtime) -> Scratch:
    """The scratch pool of ``rt`` (made on first use, gone with the runtime)."""
    return rt.cached(("cltex.device", "scratch"), lambda: Scratch(rt))


# Identity cache ----------------------------------------------------------------------
class _Entry:
    __slots__ = ("ref", "strong", "value", "nbytes")

    def __init__(self, ref, strong, value, nbytes):
        self.ref, self.strong, self.value, self.nbytes = ref, strong, value, nbytes


class IdentityCache:
    """Values derived from host objects, keyed by (kind, the object's identity).

    An entry holds a weak reference to its object where the object allows one (an
    ndarray, a GBuffer, a Mesh) and goes when the object dies; otherwise it holds the
    object itself, so its id cannot be reused while cached. The least recently used
    entries go first once there are more than ``entries`` or their device bytes exceed
    ``limit``. The objects must not change while cached: callers key only read-only arrays
    and frozen objects."""

    def __init__(self, entries: int, limit: int):
        self.entries, self.limit = int(entries), int(limit)
        self._map: "OrderedDict[tuple, _Entry]" = OrderedDict()
        self._lock = threading.RLock()
        self._making: dict = {}          # key -> [lock, waiters] while a value is made

    def get_or_make(self, obj, kind: str, make, nbytes: int | None = None):
        """``get``, else ``put`` of ``make()``: made once however many threads ask at once
        (the others wait for it; a render's bands and capture all want the scene's corner
        table at their start, and each made it: ~5 ms of CPU apiece)."""
        value = self.get(obj, kind)
        if value is not None:
            return value
        key = (kind, id(obj))
        with self._lock:
            slot = self._making.setdefault(key, [threading.Lock(), 0])
            slot[1] += 1
        try:
            with slot[0]:
                value = self.get(obj, kind)
                if value is None:
                    value = self.put(obj, kind, make(), nbytes)
        finally:
            with self._lock:
                slot[1] -= 1
                if not slot[1]:
                    self._making.pop(key, None)
        return value

    def get(self, obj, kind: str):
        with self._lock:
            key = (kind, id(obj))
            e = self._map.get(key)
            if e is None or (e.ref() if e.ref is not None else e.strong) is not obj:
                return None
            self._map.move_to_end(key)
            return e.value

    def put(self, obj, kind: str, value, nbytes: int | None = None):
        key = (kind, id(obj))
        if nbytes is None:
            nbytes = _device_bytes(value)

        def drop(_ref, key=key):
            with self._lock:
                e = self._map.get(key)
                if e is not None and e.ref is _ref:
                    del self._map[key]

        try:
            ref, strong = weakref.ref(obj, drop), None
        except TypeError:
            ref, strong = None, obj
        with self._lock:
            self._map[key] = _Entry(ref, strong, value, int(nbytes))
            self._map.move_to_end(key)
            total = sum(e.nbytes for e in self._map.values())
            while len(self._map) > 1 and (len(self._map) > self.entries or total > self.limit):
                _, old = self._map.popitem(last=False)
                total -= old.nbytes
        return value

    def drop(self, obj) -> None:
        """Drop every entry keyed on ``obj``."""
        with self._lock:
            for key in [k for k in self._map if k[1] == id(obj)]:
                e = self._map[key]
                if (e.ref() if e.ref is not None else e.strong) is obj:
                    del self._map[key]

    def __len__(self) -> int:
        return len(self._map)


def _device_bytes(value) -> int:
    """Bytes of the OpenCL buffers in ``value`` (a buffer, or a tuple / list / object with
    ``buf``, ``__dict__`` or slots holding some), for the cache's memory limit."""
    import pyopencl as cl

    seen, total, todo = set(), 0, [value]
    while todo:
        v = todo.pop()
        if id(v) in seen:
            continue
        seen.add(id(v))
        if isinstance(v, cl.MemoryObjectHolder):
            total += v.size
        elif isinstance(v, (tuple, list)):
            todo.extend(v)
        elif isinstance(v, dict):
            todo.extend(v.values())
        elif hasattr(v, "__dataclass_fields__"):
            todo.extend(getattr(v, f) for f in v.__dataclass_fields__)
        elif isinstance(v, np.ndarray):
            total += v.nbytes
    return total


def cache(rt: Runtime) -> IdentityCache:
    """The identity cache of ``rt`` (made on first use, gone with the runtime)."""
    return rt.cached(("cltex.device", "cache"), lambda: IdentityCache(
        CACHE_ENTRIES, int(rt.device.global_mem_size * CACHE_FRACTION)))


def cached(rt: Runtime, obj, kind: str, make, nbytes: int | None = None):
    """``make()``'s value for (``obj``, ``kind``) on ``rt``, made once while ``obj`` lives
    and stays among the recently used (``IdentityCache``)."""
    return cache(rt).get_or_make(obj, kind, make, nbytes)


def release(obj) -> None:
    """Drop every runtime's cached device data made from ``obj`` now."""
    for rt in Runtime.instances():
        c = rt.peek(("cltex.device", "cache"))
        if c is not None:
            c.drop(obj)


def read_only(arr) -> bool:
    """True if nobody can write ``arr``'s memory through NumPy: it and every array it
    views are read-only (bytes-backed arrays count as read-only). Only such arrays may be
    cached by identity: a writable one could change behind the cache's back."""
    a = arr
    while isinstance(a, np.ndarray):
        if a.flags.writeable:
            return False
        a = a.base
    return a is None or isinstance(a, bytes)
