"""NLE's reset without reloading NetHack: the game's library stays mapped and its globals are restored.

NLE gives every env a private copy of ``libnethack.so`` and, on every reset, ends the game, ``dlclose``s
that copy and ``dlopen``s it again (``nle_reset`` in NLE's ``sys/unix/nledl.c``), only to get NetHack's
global variables back to their initial values. Profiled on MiniHack-Room-Random-5x5 (``perf``), the
reload, not NetHack, is most of a reset: the unmapping, the dynamic linker's relocations and symbol
lookups, the lazy binding of every function again and the page faults of touching a fresh image took
about half of the reset's CPU; NetHack's own start-up about a sixth.

:class:`KeptImage` does the same thing for less: NetHack's globals are the library's ``.data`` and
``.bss`` sections, so the first load of an env's copy is kept (a snapshot of those bytes is taken right
after the ``dlopen``, before NetHack's start), and each later reset, instead of unmapping and mapping
the file again, copies the snapshot back over those sections (about 300 KB). Nothing else of the image
changes between games: the code and read-only data are never written, the relocated pointers in
``.data`` are the snapshot's because the image never moves, and the lazily bound function addresses
(``.got.plt``, outside the restored range) stay valid. The C++ part of NLE's window port has one static
container with heap storage (a ``std::deque`` of window-call names, at most a few deep); restoring its
header returns it to its empty state over the same storage, so nothing it points to is freed twice.

How it is hooked, without changing NLE: ``_pynethack`` calls ``dlopen`` and ``dlclose`` through its PLT,
so :func:`install` points those two GOT slots of ``_pynethack``'s image at this module's functions. They
pass every call through to the C library, except for the library path of an env that is inside
:meth:`KeptImage.resetting`: there a ``dlclose`` only marks the image closed, and the ``dlopen`` that
follows restores it. A close outside a reset (the env's ``close``, its garbage collection) unloads the
image for real, as NLE always did.

Where this does not apply (another NLE build, another platform, or ``DPNET_KEEP_NETHACK=0`` in the
environment) :func:`keep_reason` says why and resets stay NLE's own. ``tests/actors/envs/test_nethack_image.py``
checks, value for value, that envs with and without it give the same episodes on the ten paper tasks,
and that memory does not grow with the number of resets.
"""

from __future__ import annotations

import ctypes
import os
import struct
import sys
import threading
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache, partial
from typing import Optional

__all__ = ["KeptImage", "install", "keep_reason"]

ENV_SWITCH = "DPNET_KEEP_NETHACK"
"""Set to ``0`` to keep NLE's own reset (reload the library every episode)."""

_RTLD_NOLOAD = 0x4
_SHT_RELA = 4
_TESTED_NLE = ("1.3.",)

_DLOPEN = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int)
_DLCLOSE = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p)
_DESTRUCTOR = ctypes.CFUNCTYPE(None, ctypes.c_void_p)


@dataclass(frozen=True)
class _Section:
    name: str
    kind: int
    addr: int
    offset: int
    size: int
    link: int


def _sections(path: str) -> tuple[bytes, list[_Section]]:
    """The raw bytes and the section headers of an x86-64 ELF shared object."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1 or struct.unpack_from("<H", data, 18)[0] != 62:
        raise ValueError(f"{path} is not a little-endian x86-64 ELF64 file")
    shoff = struct.unpack_from("<Q", data, 0x28)[0]
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x3A)
    raw = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize) for i in range(shnum)]
    names_at = raw[shstrndx][4]

    def name(offset: int) -> str:
        start = names_at + offset
        return data[start:data.index(b"\0", start)].decode()

    return data, [_Section(name(r[0]), r[1], r[3], r[4], r[5], r[6]) for r in raw]


def _relro(path: str) -> tuple[int, int]:
    """[start, end) of the object's ``PT_GNU_RELRO`` segment, read-only once relocated; (0, 0) if none."""
    with open(path, "rb") as f:
        data = f.read()
    phoff = struct.unpack_from("<Q", data, 0x20)[0]
    phentsize, phnum = struct.unpack_from("<HH", data, 0x36)
    for i in range(phnum):
        kind, _, _, vaddr, _, _, memsz, _ = struct.unpack_from("<IIQQQQQQ", data, phoff + i * phentsize)
        if kind == 0x6474E552:  # PT_GNU_RELRO
            return vaddr, vaddr + memsz
    return 0, 0


def _symbol_name(data: bytes, dynsym: _Section, dynstr: _Section, index: int) -> tuple[str, int]:
    """Name and value of entry ``index`` of a dynamic symbol table."""
    st_name = struct.unpack_from("<I", data, dynsym.offset + 24 * index)[0]
    value = struct.unpack_from("<Q", data, dynsym.offset + 24 * index + 8)[0]
    start = dynstr.offset + st_name
    return data[start:data.index(b"\0", start)].decode(), value


def _plt_slots(path: str, symbols: set[str]) -> dict[str, int]:
    """Symbol -> offset of its GOT slot, from the object's PLT relocations (``.rela.plt``)."""
    data, sections = _sections(path)
    rela = next((s for s in sections if s.name == ".rela.plt" and s.kind == _SHT_RELA), None)
    if rela is None:
        return {}
    dynsym = sections[rela.link]
    dynstr = sections[dynsym.link]
    slots = {}
    for i in range(rela.size // 24):
        offset, info, _ = struct.unpack_from("<QQq", data, rela.offset + 24 * i)
        symbol, _ = _symbol_name(data, dynsym, dynstr, info >> 32)
        if symbol in symbols and info & 0xFFFFFFFF == 7:  # R_X86_64_JUMP_SLOT
            slots[symbol] = offset
    return slots


def _defined_symbols(path: str, symbols: set[str]) -> dict[str, int]:
    """Symbol -> its offset in the image, for the named symbols the object defines (``.dynsym``)."""
    data, sections = _sections(path)
    dynsym = next((s for s in sections if s.name == ".dynsym"), None)
    if dynsym is None:
        return {}
    dynstr = sections[dynsym.link]
    found = {}
    for i in range(1, dynsym.size // 24):
        symbol, value = _symbol_name(data, dynsym, dynstr, i)
        if symbol in symbols and value:
            found[symbol] = value
    return found


def _globals_range(path: str) -> tuple[int, int]:
    """(offset, size) of the library's ``.data`` + ``.bss`` in its image: NetHack's global variables."""
    _, sections = _sections(path)
    by_name = {s.name: s for s in sections}
    if ".tdata" in by_name or ".tbss" in by_name:
        raise ValueError(f"{path} has thread-local data, which a restore of .data/.bss would miss")
    if ".data" not in by_name or ".bss" not in by_name:
        raise ValueError(f"{path} lacks a .data or .bss section")
    start, end = by_name[".data"].addr, by_name[".bss"].addr + by_name[".bss"].size
    between = [s.name for s in sections if s.size and start < s.addr < end and s.name not in (".data", ".bss")]
    if between:
        raise ValueError(f"{path}: sections {between} lie between .data and .bss")
    relro_start, relro_end = _relro(path)
    if start < relro_end and relro_start < end:
        raise ValueError(f"{path}: .data/.bss overlap its read-only-after-relocation segment")
    return start, end - start


_WINDOW_PORT = "_ZN10nethack_rl9NetHackRL8instanceE"
"""``std::unique_ptr<NetHackRL> NetHackRL::instance``: the window port's state, heap-allocated per game."""
_WINDOW_PORT_DTOR = "_ZNSt10unique_ptrIN10nethack_rl9NetHackRLESt14default_deleteIS1_EED1Ev"
"""That unique_ptr's destructor, which ``dlclose`` runs (a static destructor) and the restore must too."""


@dataclass(frozen=True)
class _Layout:
    """Where NetHack's state lies in an image of ``libnethack.so`` (offsets from its load address)."""

    data_offset: int
    data_size: int
    window_port: int
    window_port_dtor: int


def _layout(path: str) -> _Layout:
    """The :class:`_Layout` of a ``libnethack.so``; ValueError if it is not the shape this module knows."""
    data_offset, data_size = _globals_range(path)
    symbols = _defined_symbols(path, {_WINDOW_PORT, _WINDOW_PORT_DTOR})
    if set(symbols) != {_WINDOW_PORT, _WINDOW_PORT_DTOR}:
        raise ValueError(f"{path} does not export NLE's window-port instance and its destructor")
    if not data_offset <= symbols[_WINDOW_PORT] < data_offset + data_size:
        raise ValueError(f"{path}: the window-port instance is not in .data/.bss")
    return _Layout(data_offset, data_size, symbols[_WINDOW_PORT], symbols[_WINDOW_PORT_DTOR])


def _image_base(path: str) -> int:
    """Load address of an already mapped shared object, from /proc/self/maps."""
    real = os.path.realpath(path)
    with open("/proc/self/maps") as maps:
        for line in maps:
            fields = line.split(maxsplit=5)
            if len(fields) == 6 and fields[5].rstrip("\n") == real and int(fields[2], 16) == 0:
                return int(fields[0].split("-")[0], 16)
    raise ValueError(f"{path} is not mapped in this process")


@dataclass
class _Image:
    """One env's library copy as the hooks see it."""

    keeping: bool = False  # inside KeptImage.resetting(): a dlclose only marks the image closed
    handle: Optional[int] = None
    base: int = 0
    snapshot: bytes = b""
    open: bool = False
    restores: int = 0
    free_window_port: Optional[Callable[[], None]] = None


class _Hooks:
    """The two replacement functions and the table of kept images, installed once per process."""

    def __init__(self, layout: _Layout) -> None:
        libc = ctypes.CDLL(None)
        self.real_dlopen = _DLOPEN(ctypes.cast(libc.dlopen, ctypes.c_void_p).value)
        self.real_dlclose = _DLCLOSE(ctypes.cast(libc.dlclose, ctypes.c_void_p).value)
        self.layout = layout
        self.data_offset, self.data_size = layout.data_offset, layout.data_size
        self.images: dict[bytes, _Image] = {}
        self.by_handle: dict[int, bytes] = {}
        self.lock = threading.Lock()
        self.dlopen = _DLOPEN(self._dlopen)  # kept referenced: C holds these pointers
        self.dlclose = _DLCLOSE(self._dlclose)

    def _dlopen(self, path: bytes, flags: int) -> Optional[int]:
        image = self.images.get(path)
        if image is None:
            return self.real_dlopen(path, flags)
        if flags & _RTLD_NOLOAD:
            # NLE asks whether the copy is still loaded and exits if so: while kept closed, it is not.
            return image.handle if image.open else (None if image.handle else self.real_dlopen(path, flags))
        if image.handle is not None and not image.open:
            ctypes.memmove(image.base + self.data_offset, image.snapshot, self.data_size)
            image.open = True
            image.restores += 1
            return image.handle
        handle = self.real_dlopen(path, flags)
        if handle and image.handle is None:
            base = ctypes.c_void_p.from_address(handle).value or 0  # struct link_map's l_addr
            image.handle, image.base, image.open = handle, base, True
            image.snapshot = ctypes.string_at(base + self.data_offset, self.data_size)
            dtor = _DESTRUCTOR(base + self.layout.window_port_dtor)
            image.free_window_port = partial(dtor, base + self.layout.window_port)
            self.by_handle[handle] = path
        return handle

    def _dlclose(self, handle: Optional[int]) -> int:
        path = self.by_handle.get(handle or 0)
        image = self.images.get(path) if path is not None else None
        if image is None or image.handle != handle:
            return self.real_dlclose(handle)
        if image.keeping and image.open:
            # What dlclose's static destructors would free and the restore would otherwise leak: the window
            # port's per-game state (its unique_ptr's destructor; a no-op if the pointer is already null).
            assert image.free_window_port is not None
            image.free_window_port()
            image.open = False
            return 0
        self.by_handle.pop(handle, None)
        image.handle, image.open, image.snapshot, image.free_window_port = None, False, b"", None
        return self.real_dlclose(handle)


_hooks: Optional[_Hooks] = None
_install_error: Optional[str] = None
_install_lock = threading.Lock()


@dataclass(frozen=True)
class _Probe:
    """What :func:`install` needs, read once from the platform and NLE's files: a reason not to hook, or
    the library's layout and the offsets of ``_pynethack``'s two GOT slots."""

    reason: Optional[str]
    layout: Optional[_Layout] = None
    slots: Optional[dict[str, int]] = None


@lru_cache(maxsize=1)
def _probe() -> _Probe:
    """The :class:`_Probe` of this process (cached: the ELF files are read once)."""
    if os.environ.get(ENV_SWITCH, "1").strip() == "0":
        return _Probe(f"{ENV_SWITCH}=0")
    if not sys.platform.startswith("linux") or struct.calcsize("P") != 8:
        return _Probe(f"only on 64-bit Linux (this is {sys.platform})")
    try:
        import nle
        from nle import _pynethack
        from nle.nethack.nethack import DLPATH
    except ImportError as exc:
        return _Probe(f"NLE is not importable ({exc})")
    version = getattr(nle, "__version__", "")
    if not version.startswith(_TESTED_NLE):
        return _Probe(f"tested with NLE {'/'.join(v + 'x' for v in _TESTED_NLE)}, this is NLE {version or '?'}")
    try:
        slots = _plt_slots(_pynethack.__file__, {"dlopen", "dlclose"})
        layout = _layout(DLPATH)
    except (OSError, ValueError, IndexError, struct.error) as exc:
        return _Probe(f"cannot read NLE's libraries: {exc}")
    if set(slots) != {"dlopen", "dlclose"}:
        return _Probe(f"_pynethack does not call dlopen and dlclose through its PLT (found {sorted(slots)})")
    start, end = _relro(_pynethack.__file__)
    if any(start <= offset < end for offset in slots.values()):
        return _Probe("_pynethack is linked with full RELRO: its GOT is read-only")
    return _Probe(None, layout, slots)


def install() -> Optional[str]:
    """Point ``_pynethack``'s dlopen/dlclose at the hooks (once per process); the reason if it cannot."""
    global _hooks, _install_error
    with _install_lock:
        if _hooks is not None or _install_error is not None:
            return _install_error
        probe = _probe()
        if probe.reason is not None:
            return probe.reason
        assert probe.layout is not None and probe.slots is not None
        from nle import _pynethack

        try:
            hooks = _Hooks(probe.layout)
            base = _image_base(_pynethack.__file__)
            for symbol, function in (("dlopen", hooks.dlopen), ("dlclose", hooks.dlclose)):
                slot = ctypes.c_void_p.from_address(base + probe.slots[symbol])
                slot.value = ctypes.cast(function, ctypes.c_void_p).value
        except (OSError, ValueError) as exc:
            _install_error = f"could not hook _pynethack: {exc}"
            warnings.warn(f"{_install_error}; NLE reloads NetHack on every reset", RuntimeWarning, stacklevel=2)
            return _install_error
        _hooks = hooks
        return None


def keep_reason() -> Optional[str]:
    """Why resets reload NetHack's library here (NLE's own reset), or None if :class:`KeptImage` keeps it."""
    return install()


class KeptImage:
    """The kept library image of one NLE env (``nle.nethack.Nethack``); see the module docstring.

    Wrap each of the env's resets in :meth:`resetting`; call :meth:`release` after the env is closed.
    """

    def __init__(self, dlpath: str) -> None:
        """Register the env's library copy (``Nethack.dlpath``) before its first reset."""
        reason = install()
        if reason is not None:
            raise RuntimeError(f"NetHack's library cannot be kept loaded: {reason}")
        assert _hooks is not None
        self._key = os.fsencode(dlpath)
        self._hooks = _hooks
        with _hooks.lock:
            stale = _hooks.images.get(self._key)
            if stale is not None and stale.handle is not None:
                raise RuntimeError(f"{dlpath} is still loaded by an env that was not closed")
            _hooks.images[self._key] = _Image()

    @property
    def loaded(self) -> bool:
        """True while the image is mapped (from the first reset until the env closes)."""
        image = self._hooks.images.get(self._key)
        return image is not None and image.handle is not None

    @property
    def restores(self) -> int:
        """How many resets restored the kept image instead of reloading it."""
        image = self._hooks.images.get(self._key)
        return image.restores if image is not None else 0

    @contextmanager
    def resetting(self) -> Iterator[None]:
        """Within this block, NLE's reset keeps the image and restores its globals instead of reloading."""
        image = self._hooks.images.get(self._key)
        if image is None:
            raise RuntimeError("reset after release()")
        image.keeping = True
        try:
            yield
        finally:
            image.keeping = False

    def release(self) -> None:
        """Forget the env's library copy (after NLE closed it, which unloaded it); safe to call twice."""
        with self._hooks.lock:
            image = self._hooks.images.get(self._key)
            if image is not None and image.handle is None:
                del self._hooks.images[self._key]
