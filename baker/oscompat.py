"""The few operating-system calls the cache needs that POSIX and Windows spell differently, so
that a bake started by the Blender extension on Windows uses the same cache code (baker/cache.py,
baker/limits.py, baker/memory.py) as one on Linux or macOS:

- advisory locks: flock on POSIX; LockFileEx on Windows (shared and exclusive, whole file);
- open flags that Windows lacks (O_NOFOLLOW, O_NONBLOCK, O_CLOEXEC are 0 there) and O_BINARY,
  which it needs (without it a descriptor translates line ends);
- fsync of a folder (POSIX: it makes a rename durable; Windows cannot open a folder that way);
- whether a process runs (os.kill(pid, 0) on POSIX; on Windows os.kill terminates the process,
  so OpenProcess and GetExitCodeProcess ask instead);
- the machine's physical memory (sysconf, or GlobalMemoryStatusEx).

On Linux and macOS every function is the call the cache made before.
"""

from __future__ import annotations

import os
import sys

WINDOWS = sys.platform == "win32"
LOCK_SH, LOCK_EX, LOCK_NB = 1, 2, 4  # fcntl's values
O_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
O_NONBLOCK = getattr(os, "O_NONBLOCK", 0)
O_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
O_BINARY = getattr(os, "O_BINARY", 0)
# fsync of a file capilla wrote: Windows' _commit needs a descriptor open for writing.
O_FSYNC_FILE = (os.O_RDWR | O_BINARY) if WINDOWS else os.O_RDONLY


def flock(fd: int, mode: int) -> None:
    """Lock the open file `fd` (LOCK_SH or LOCK_EX, with LOCK_NB: BlockingIOError when another
    process holds it). Closing the file releases the lock."""
    if not WINDOWS:
        import fcntl

        fcntl.flock(fd, mode)
        return
    import ctypes
    import msvcrt
    from ctypes import wintypes

    class Overlapped(ctypes.Structure):
        _fields_ = [
            ("Internal", ctypes.c_void_p),
            ("InternalHigh", ctypes.c_void_p),
            ("Offset", wintypes.DWORD),
            ("OffsetHigh", wintypes.DWORD),
            ("hEvent", wintypes.HANDLE),
        ]

    kernel32 = ctypes.WinDLL("kernel32", use_last_error=True)
    flags = (2 if mode & LOCK_EX else 0) | (1 if mode & LOCK_NB else 0)  # EXCLUSIVE, IMMEDIATELY
    handle = wintypes.HANDLE(msvcrt.get_osfhandle(fd))
    overlapped = Overlapped()
    whole = wintypes.DWORD(0xFFFFFFFF)
    if not kernel32.LockFileEx(handle, flags, 0, whole, whole, ctypes.byref(overlapped)):
        error = ctypes.get_last_error()
        if error in (33, 997):  # ERROR_LOCK_VIOLATION, ERROR_IO_PENDING
            raise BlockingIOError(f"the file is locked by another process ({error})")
        raise ctypes.WinError(error)


def fsync_dir(folder: str | os.PathLike) -> None:
    """Make a rename in `folder` durable (POSIX); Windows' rename needs no folder fsync."""
    if WINDOWS:
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def pid_alive(pid: int) -> bool:
    """Whether process `pid` runs."""
    if WINDOWS:
        return _windows_pid_alive(pid)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _windows_pid_alive(pid: int) -> bool:
    import ctypes
    from ctypes import wintypes

    kernel32 = ctypes.WinDLL("kernel32", use_last_error=True)
    handle = kernel32.OpenProcess(0x1000, False, pid)  # PROCESS_QUERY_LIMITED_INFORMATION
    if not handle:
        return ctypes.get_last_error() == 5  # ERROR_ACCESS_DENIED: it exists, not ours
    try:
        code = wintypes.DWORD()
        kernel32.GetExitCodeProcess(handle, ctypes.byref(code))
        return code.value == 259  # STILL_ACTIVE
    finally:
        kernel32.CloseHandle(handle)


def physical_memory() -> float:
    """The machine's physical memory in bytes."""
    if not WINDOWS:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    import ctypes

    class MemoryStatus(ctypes.Structure):
        _fields_ = [("dwLength", ctypes.c_ulong), ("dwMemoryLoad", ctypes.c_ulong)] + [
            (name, ctypes.c_ulonglong)
            for name in (
                "ullTotalPhys",
                "ullAvailPhys",
                "ullTotalPageFile",
                "ullAvailPageFile",
                "ullTotalVirtual",
                "ullAvailVirtual",
                "ullAvailExtendedVirtual",
            )
        ]

    status = MemoryStatus()
    status.dwLength = ctypes.sizeof(MemoryStatus)
    ctypes.windll.kernel32.GlobalMemoryStatusEx(ctypes.byref(status))
    return float(status.ullTotalPhys)
