"""Many bodies' states read and written in one compiled call, through PyBullet's own C API on
PyBullet's own client.

PyBullet has no call for the state of several bodies, and its per-body calls send the physics
server one command each: ``getBasePositionAndOrientation`` and ``getBaseVelocity`` one full state
request each, ``resetBasePositionAndOrientation`` and ``resetBaseVelocity`` one pose command each,
about 0.8 us a call. The engine reads every moving body and writes every jointed one back each
step: 32 calls on the eleven-part mechanism, more than half as long as Bullet's own step there.
The C functions behind those calls (Bullet's ``PhysicsClientC_API.h``, exported by the pybullet
module) give a body's pose and velocity from one state request and set both with one pose
command; called from numba, the calls for 8 bodies take about 8 us instead of 28 (bench/loop_cost.md).

The server applies a pose command with both pose and velocity exactly as the two commands
PyBullet sends (its velocity is set last either way), and a state request changes nothing.

pybullet keeps each client's handle in its module's table ``sPhysicsClients1``; its address comes
from the module's ELF symbol table (pyelftools). ``client_handle`` checks the fast path on the
engine's own bodies against PyBullet's getters before it is used, and gives None (the engine then
makes PyBullet's per-body calls) wherever anything differs: another pybullet build, a stripped
module, another platform.
"""

from __future__ import annotations

import ctypes
import functools

import llvmlite.binding
import numpy as np
import pybullet
from numba import njit, types
from numba import carray
from numba.extending import intrinsic

from virdas_ros.physics import state_kernel
from virdas_ros.physics.numba_cache import depends_on
from virdas_ros.physics.state_kernel import pack_rows, unpack_rows

# The server's status of a completed state request and of a completed command
# (EnumSharedMemoryServerStatus in Bullet's SharedMemoryPublic.h); checked at start-up.
ACTUAL_STATE_COMPLETED = 21
COMMAND_COMPLETED = 2

_HANDLE_TABLE = "sPhysicsClients1"
_MAX_CLIENTS = 1024  # MAX_PHYSICS_CLIENTS of pybullet.c
_ANCHOR = "b3CanSubmitCommand"  # an exported function: the module's load address from its symbol value

_u64, _i32, _f64 = types.uint64, types.int32, types.float64
_C_FUNCTIONS = {  # name: numba signature (every pointer an unsigned 64-bit integer)
    "b3RequestActualStateCommandInit": _u64(_u64, _i32),
    "b3SubmitClientCommandAndWaitStatus": _u64(_u64, _u64),
    "b3GetStatusType": _i32(_u64),
    "b3GetStatusActualState": _i32(_u64, _u64, _u64, _u64, _u64, _u64, _u64, _u64),
    "b3CreatePoseCommandInit": _u64(_u64, _i32),
    "b3CreatePoseCommandSetBasePosition": _i32(_u64, _f64, _f64, _f64),
    "b3CreatePoseCommandSetBaseOrientation": _i32(_u64, _f64, _f64, _f64, _f64),
    "b3CreatePoseCommandSetBaseLinearVelocity": _i32(_u64, _u64),
    "b3CreatePoseCommandSetBaseAngularVelocity": _i32(_u64, _u64),
}


@functools.cache
def _module_library() -> ctypes.CDLL | None:
    """The loaded pybullet module as a library whose C functions numba's code may call, or None."""
    try:
        library = ctypes.CDLL(pybullet.__file__)
        for name in _C_FUNCTIONS:
            # numba's compiled code (and its cache) names the functions; LLVM resolves them here
            llvmlite.binding.add_symbol(name, ctypes.cast(getattr(library, name), ctypes.c_void_p).value)
    except (OSError, AttributeError):
        return None
    return library


@functools.cache
def _handle_table_address() -> int | None:
    """The address of pybullet's table of client handles in this process, or None."""
    library = _module_library()
    if library is None:
        return None
    try:
        from elftools.elf.elffile import ELFFile
        from elftools.common.exceptions import ELFError

        with open(pybullet.__file__, "rb") as stream:
            elf = ELFFile(stream)
            symbols, names = elf.get_section_by_name(".symtab"), elf.get_section_by_name(".strtab")
            if symbols is None or names is None or elf.elfclass != 64 or not elf.little_endian:
                return None
            values = _symbol_values(symbols.data(), names.data(), (_HANDLE_TABLE, _ANCHOR))
    except (OSError, ImportError, ELFError):
        return None
    anchor_address = ctypes.cast(getattr(library, _ANCHOR), ctypes.c_void_p).value
    if values is None or anchor_address is None:
        return None
    return anchor_address - values[_ANCHOR] + values[_HANDLE_TABLE]


def _symbol_values(symbol_table: bytes, string_table: bytes, wanted: tuple[str, ...]) -> dict[str, int] | None:
    """The values of the symbols ``wanted`` in an ELF64 little-endian symbol table (each must be unique)."""
    entry = np.dtype([("name", "<u4"), ("info", "u1"), ("other", "u1"), ("section", "<u2"), ("value", "<u8"),
                      ("size", "<u8")])
    table = np.frombuffer(symbol_table, dtype=entry, count=len(symbol_table) // entry.itemsize)
    values = {}
    for name in wanted:
        key = name.encode() + b"\0"
        offsets, start = [], string_table.find(key)
        while start >= 0:
            if start == 0 or string_table[start - 1] == 0:  # a whole name, not the end of a longer one
                offsets.append(start)
            start = string_table.find(key, start + 1)
        matches = table["value"][np.isin(table["name"], offsets) & (table["value"] != 0)]
        if len(set(matches.tolist())) != 1:
            return None
        values[name] = int(matches[0])
    return values


def client_handle(client: int, body_ids: list[int]) -> int | None:
    """pybullet's handle of ``client`` for the compiled calls of this module, or None where they do not
    do on ``body_ids`` what PyBullet's calls do: read what its getters read, and write what its two
    reset calls write (the world is put back as it was after the check)."""
    table = _handle_table_address()
    if table is None or not 0 <= client < _MAX_CLIENTS:
        return None
    handle = ctypes.c_uint64.from_address(table + 8 * client).value
    if handle == 0:
        return None
    ids = np.asarray(body_ids, dtype=np.int32)
    saved = pybullet.saveState(physicsClientId=client)
    try:
        expected = _pybullet_rows(client, body_ids)
        rows = np.zeros((len(ids), 13))
        if read_rows(np.uint64(handle), ids, rows) != len(ids) or not np.array_equal(rows, expected):
            return None
        for body_id, row in zip(body_ids, expected.tolist()):
            pybullet.resetBasePositionAndOrientation(body_id, row[0:3], row[3:7], client)
            pybullet.resetBaseVelocity(body_id, row[7:10], row[10:13], client)
        written_by_pybullet = _pybullet_rows(client, body_ids)
        pybullet.restoreState(saved, physicsClientId=client)
        if write_rows(np.uint64(handle), ids, expected) != len(ids):
            return None
        return handle if np.array_equal(_pybullet_rows(client, body_ids), written_by_pybullet) else None
    finally:
        pybullet.restoreState(saved, physicsClientId=client)
        pybullet.removeState(saved, physicsClientId=client)


def _pybullet_rows(client: int, body_ids: list[int]) -> np.ndarray:
    """Rows as ``read_rows`` gives them, from PyBullet's getters."""
    rows = [[*position, *quaternion, *linear, *angular] for (position, quaternion), (linear, angular) in
            ((pybullet.getBasePositionAndOrientation(i, client), pybullet.getBaseVelocity(i, client)) for i in body_ids)]
    return np.array(rows, dtype=float).reshape(-1, 13)


def available() -> bool:
    """Whether this process can make the compiled calls at all (the module's functions and table found)."""
    return _handle_table_address() is not None


# --- the compiled calls ------------------------------------------------------------------------
_module_library()  # before the functions below compile or load from numba's cache
(_request_state, _submit, _status_type, _actual_state, _pose_command, _set_position, _set_orientation,
 _set_linear_velocity, _set_angular_velocity) = (types.ExternalFunction(name, signature)
                                                 for name, signature in _C_FUNCTIONS.items())


@intrinsic
def _doubles_at(typingctx, address):
    """The integer ``address`` as a pointer to doubles (what the server's state request points to)."""
    signature = types.CPointer(types.float64)(address)

    def codegen(context, builder, signature, arguments):
        return builder.inttoptr(arguments[0], context.get_value_type(types.CPointer(types.float64)))
    return signature, codegen


@njit(cache=True)
def read_rows(handle, body_ids, rows):
    """Rows (k, 13) of position, quaternion xyzw, linear and angular velocity of ``body_ids`` (one state
    request each); returns how many were read (fewer: a request failed, the rest untouched)."""
    pointers = np.zeros(2, dtype=np.uint64)  # where the server's status points to its q and q-dot
    address = pointers.ctypes.data
    for k in range(body_ids.shape[0]):
        status = _submit(handle, _request_state(handle, body_ids[k]))
        if _status_type(status) != ACTUAL_STATE_COMPLETED:
            return k
        _actual_state(status, 0, 0, 0, 0, address, address + 8, 0)
        q = carray(_doubles_at(pointers[0]), 7)
        q_dot = carray(_doubles_at(pointers[1]), 6)
        for a in range(7):
            rows[k, a] = q[a]
        for a in range(6):
            rows[k, 7 + a] = q_dot[a]
    return body_ids.shape[0]


@njit(cache=True)
def write_rows(handle, body_ids, rows):
    """Set pose and velocity of ``body_ids`` from rows (k, 13) as ``read_rows`` gives them (one pose
    command each); returns how many were set (fewer: a command failed)."""
    address = rows.ctypes.data
    stride = rows.strides[0]
    for k in range(body_ids.shape[0]):
        command = _pose_command(handle, body_ids[k])
        _set_position(command, rows[k, 0], rows[k, 1], rows[k, 2])
        _set_orientation(command, rows[k, 3], rows[k, 4], rows[k, 5], rows[k, 6])
        _set_linear_velocity(command, address + k * stride + 7 * 8)
        _set_angular_velocity(command, address + k * stride + 10 * 8)
        if _status_type(_submit(handle, command)) != COMMAND_COMPLETED:
            return k
    return body_ids.shape[0]


@njit(cache=True)
def read_states(handle, body_ids, indices, positions, rotations, linear, angular):
    """``read_rows`` of ``body_ids[indices]`` into the state arrays at ``indices`` (``state_kernel.unpack_rows``);
    returns how many were read (the states are left as they were unless all were)."""
    rows = np.empty((indices.shape[0], 13))
    done = read_rows(handle, body_ids[indices], rows)
    if done == indices.shape[0]:
        unpack_rows(rows, indices, positions, rotations, linear, angular)
    return done


@njit(cache=True)
def write_states(handle, body_ids, indices, positions, rotations, linear, angular):
    """The state arrays at ``indices`` (``state_kernel.pack_rows``) written to ``body_ids[indices]``; returns how
    many were set."""
    return write_rows(handle, body_ids[indices], pack_rows(indices, positions, rotations, linear, angular))


depends_on((read_states, write_states), state_kernel)

_warm = False


def warm_up() -> None:
    """Load (or compile) the calls once per process, on no bodies; tools/setup.sh runs it first."""
    global _warm
    if _warm or not available():
        return
    handle = np.uint64(0)
    none = np.zeros(0, dtype=np.int64)
    states = (np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    ids = np.zeros(0, dtype=np.int32)
    read_states(handle, ids, none, *states)
    write_states(handle, ids, none, *states)
    read_rows(handle, ids, np.zeros((0, 13)))
    write_rows(handle, ids, np.zeros((0, 13)))
    _warm = True


if __name__ == "__main__":
    warm_up()
