"""A timed process exit that needs no GIL: the last resort of a node whose rclpy teardown hangs
inside a C call.

The teardown watchdog of ``node_main`` is a Python thread. When rclpy's C code blocks while
holding the GIL (seen: a restarted tracker driver stuck in ``Node.destroy_node``'s
``destroy_when_not_in_use`` for over 15 s, its watchdog thread never scheduled), that watchdog
never runs and the launcher aborts the node. This timer is a native thread running compiled code
(a numba ``cfunc`` calling libc's ``usleep``, ``write`` and ``_exit``): when its time is up it
writes its warning to standard error and ends the process with exit code 0, GIL or not.
Cancelling sets a flag the thread checks every 0.1 s.
"""

from __future__ import annotations

import ctypes

import numpy as np
from numba import carray, cfunc, types
from numba.extending import intrinsic

_POLL_US = 100_000
# The thread's state, an int64 array: its time [us], the cancel flag, the message's address and length.
_TIMEOUT_US, _CANCELLED, _MESSAGE_ADDRESS, _MESSAGE_LENGTH = 0, 1, 2, 3

_usleep = types.ExternalFunction("usleep", types.int32(types.uint32))
_write = types.ExternalFunction("write", types.intp(types.int32, types.voidptr, types.uintp))
_exit = types.ExternalFunction("_exit", types.void(types.int32))


@intrinsic
def _as_pointer(typingctx, address):
    """An integer address as a pointer."""
    signature = types.voidptr(address)

    def codegen(context, builder, signature, arguments):
        return builder.inttoptr(arguments[0], context.get_value_type(types.voidptr))
    return signature, codegen


@cfunc(types.voidptr(types.voidptr), cache=True)
def _watch(argument):
    """The thread: wait the state's time unless cancelled, then write the message and _exit(0)."""
    state = carray(argument, 4, np.int64)
    waited = 0
    while waited < state[_TIMEOUT_US]:
        if state[_CANCELLED] != 0:
            return argument
        _usleep(_POLL_US)
        waited += _POLL_US
    if state[_CANCELLED] != 0:
        return argument
    _write(2, _as_pointer(state[_MESSAGE_ADDRESS]), state[_MESSAGE_LENGTH])
    _exit(0)
    return argument


_libc = ctypes.CDLL(None)
_libc.pthread_create.argtypes = [ctypes.POINTER(ctypes.c_ulong), ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
_libc.pthread_create.restype = ctypes.c_int
_libc.pthread_detach.argtypes = [ctypes.c_ulong]
_libc.pthread_detach.restype = ctypes.c_int
# Every timer's state and message, kept for the life of the process: a cancelled thread may still be
# reading its state for up to 0.1 s.
_KEPT: list[tuple[np.ndarray, object]] = []


class ExitTimer:
    """``_exit(0)`` after ``timeout_s`` with ``message`` on standard error, unless cancelled first."""

    def __init__(self, timeout_s: float, message: str):
        text = message.encode() if message.endswith("\n") else (message + "\n").encode()
        self._state = np.array([int(timeout_s * 1e6), 0, 0, len(text)], dtype=np.int64)
        buffer = ctypes.create_string_buffer(text, len(text))
        self._state[_MESSAGE_ADDRESS] = ctypes.addressof(buffer)
        _KEPT.append((self._state, buffer))
        thread = ctypes.c_ulong()
        if _libc.pthread_create(ctypes.byref(thread), None, _watch.address, self._state.ctypes.data) != 0:
            raise OSError("pthread_create failed: no exit timer")
        _libc.pthread_detach(thread)

    def cancel(self) -> None:
        self._state[_CANCELLED] = 1
