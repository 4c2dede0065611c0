"""
A subscription whose callback learns which publisher (writer GID) sent each message.

Jazzy's rclpy hands a subscription callback the message info without ``publisher_gid``
(``take_message`` copies only the timestamps and sequence numbers), so a message cannot be
told from another publisher's. rcl has it: ``rcl_take_serialized_message`` fills the whole
``rmw_message_info_t``. :class:`GidSubscription` is an rclpy ``Waitable`` around a plain rcl
subscription: the executor waits on it like on any subscription, and its take goes through
``rcl_take_serialized_message`` (ctypes, on the rcl already loaded by rclpy), then rclpy's own
``deserialize_message``. The GID is the one ``get_publishers_info_by_topic`` lists as the
writer's ``endpoint_gid`` (same 16 bytes), so the graph says which node sent the message.
"""
from __future__ import annotations

import ctypes
from typing import Any, Callable

from ipc_lmi.errors import ConfigError
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.type_support import check_is_valid_msg_type
from rclpy.waitable import NumberOfEntities, Waitable

GID_SIZE = 16  # RMW_GID_STORAGE_SIZE of Jazzy's rmw/types.h
RCL_RET_OK = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401
# A take buffer grown beyond this by one large message is given back after the message.
KEEP_BUFFER_BYTES = 1 << 16


class _Allocator(ctypes.Structure):
    _fields_ = [('allocate', ctypes.c_void_p), ('deallocate', ctypes.c_void_p),
                ('reallocate', ctypes.c_void_p), ('zero_allocate', ctypes.c_void_p),
                ('state', ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):  # rcutils_uint8_array_t = rmw_serialized_message_t
    _fields_ = [('buffer', ctypes.POINTER(ctypes.c_uint8)), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t), ('allocator', _Allocator)]


class _Gid(ctypes.Structure):
    _fields_ = [('implementation_identifier', ctypes.c_char_p),
                ('data', ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [('source_timestamp', ctypes.c_int64), ('received_timestamp', ctypes.c_int64),
                ('publication_sequence_number', ctypes.c_uint64),
                ('reception_sequence_number', ctypes.c_uint64), ('publisher_gid', _Gid),
                ('from_intra_process', ctypes.c_bool)]


def _libraries() -> tuple[Any, Any]:
    """Return rcl and rcutils as loaded by rclpy (dlopen by soname finds the loaded copy)."""
    try:
        rcl, rcutils = ctypes.CDLL('librcl.so'), ctypes.CDLL('librcutils.so')
        rcl.rcl_take_serialized_message.argtypes = [
            ctypes.c_void_p, ctypes.POINTER(_Uint8Array), ctypes.POINTER(_MessageInfo),
            ctypes.c_void_p]
        rcl.rcl_take_serialized_message.restype = ctypes.c_int
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_uint8_array_init.argtypes = [
            ctypes.POINTER(_Uint8Array), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
        rcutils.rcutils_uint8_array_init.restype = ctypes.c_int
        rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        rcutils.rcutils_uint8_array_fini.restype = ctypes.c_int
    except (OSError, AttributeError) as err:
        raise ConfigError(f'cannot read publisher GIDs from rcl ({err}): the controller needs '
                          'them to tell its plant and gain service from other publishers') from err
    return rcl, rcutils


Callback = Callable[[Any, dict[str, Any]], Any]
# Keys of the message info a callback gets.
PUBLISHER_GID = 'publisher_gid'
SEQUENCE_NUMBER = 'publication_sequence_number'
RECEIVED_TIMESTAMP = 'received_timestamp'   # ns on the system (real-time) clock, 0 if unknown


def graph_writers(node: Node, resolved_topic: str) -> list[tuple[bytes, str, str]]:
    """Return (endpoint GID, node name, node namespace) of each publisher on the topic."""
    return [(bytes(info.endpoint_gid), info.node_name, info.node_namespace)
            for info in node.get_publishers_info_by_topic(resolved_topic)]


class GidSubscription(Waitable):
    """
    Subscribe to ``topic``; ``callback(msg, info)`` gets ``info[PUBLISHER_GID]`` (bytes).

    ``info`` also has ``publication_sequence_number`` and ``source_timestamp`` as rclpy's own
    message info does. With ``raw`` the callback gets the serialized bytes (CDR) instead of a
    message, to read what it needs itself. With ``polled`` no executor waits on it: its owner
    takes what is waiting with :meth:`poll`, when it needs it (the controller's loop thread, at
    each deadline), so no thread wakes per message. Call :meth:`destroy` before the node is
    destroyed.
    """

    def __init__(self, node: Node, msg_type: Any, topic: str, callback: Callback,
                 qos: QoSProfile, raw: bool = False, polled: bool = False) -> None:
        super().__init__(node.default_callback_group)
        self._raw = raw   # hand the callback the serialized bytes, not a message
        self._rcl, self._rcutils = _libraries()
        self._type = msg_type
        self._callback = callback
        self._index = 0
        check_is_valid_msg_type(msg_type)
        with node.handle:
            self._handle = _rclpy.Subscription(node.handle, msg_type, topic,
                                               qos.get_c_qos_profile())
        self._buffer = _Uint8Array()
        self._init_buffer()
        self._info = _MessageInfo()
        self._node = node
        self._destroyed = False
        self._polled = polled
        if not polled:
            node.add_waitable(self)

    def _init_buffer(self) -> None:
        allocator = self._rcutils.rcutils_get_default_allocator()
        if self._rcutils.rcutils_uint8_array_init(ctypes.byref(self._buffer), 0,
                                                  ctypes.byref(allocator)) != RCL_RET_OK:
            raise ConfigError('cannot initialise a serialized message buffer')

    @property
    def topic_name(self) -> str:
        """Return the resolved topic name."""
        return str(self._handle.get_topic_name())

    def get_publisher_count(self) -> int:
        """Return the number of publishers matched to this subscription."""
        return int(self._handle.get_publisher_count())

    def destroy(self) -> None:
        """
        Remove from the node and free the rcl subscription and the buffer (once; idempotent).

        Safe while an executor spins (the controller re-creates its gain subscription from a
        callback): the EventsExecutor drops a removed waitable only at its next entity update,
        and may still hand it a message event queued before that; ``take_data`` then takes
        nothing. The rcl subscription itself is freed once no executor holds it
        (``destroy_when_not_in_use``: the EventsExecutor holds it while it watches it).
        """
        if self._destroyed:
            return
        self._destroyed = True
        if not self._polled:
            self._node.remove_waitable(self)
        self._handle.destroy_when_not_in_use()
        self._rcutils.rcutils_uint8_array_fini(ctypes.byref(self._buffer))

    def poll(self, limit: int) -> int:
        """
        Take up to ``limit`` waiting messages now, calling the callback on each; return how many.

        For a ``polled`` subscription, from one thread at a time (no executor takes from it).
        The limit bounds the work of one poll when messages come faster than they are taken.
        """
        taken = 0
        while taken < limit and (message := self.take_data()) is not None:
            data, info = message
            self._callback(data if self._raw else deserialize_message(data, self._type), info)
            taken += 1
        return taken

    # -- Waitable ---------------------------------------------------------------------------
    def __enter__(self) -> None:
        self._handle.__enter__()

    def __exit__(self, t: Any, v: Any, tb: Any) -> None:
        self._handle.__exit__(t, v, tb)

    def get_num_entities(self) -> NumberOfEntities:
        """Return one subscription."""
        return NumberOfEntities(num_subs=1)

    def add_to_wait_set(self, wait_set: Any) -> None:
        """Add the rcl subscription to the executor's wait set."""
        self._index = wait_set.add_subscription(self._handle)

    def is_ready(self, wait_set: Any) -> bool:
        """Tell whether a message is waiting."""
        return bool(wait_set.is_ready('subscription', self._index))

    def take_data(self) -> tuple[bytes, dict[str, Any]] | None:
        """Take one message (serialized) and its writer's GID; None if none was there."""
        if self._destroyed:   # an event queued before the executor let go of this waitable
            return None
        info = self._info
        with self._handle:
            ret = self._rcl.rcl_take_serialized_message(
                self._handle.pointer, ctypes.byref(self._buffer), ctypes.byref(info), None)
        if ret == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        if ret != RCL_RET_OK:
            raise RuntimeError(f'rcl_take_serialized_message failed ({ret}) on {self.topic_name}')
        data = ctypes.string_at(self._buffer.buffer, self._buffer.buffer_length)
        if self._buffer.buffer_capacity > KEEP_BUFFER_BYTES:
            self._rcutils.rcutils_uint8_array_fini(ctypes.byref(self._buffer))
            self._init_buffer()
        return data, {PUBLISHER_GID: bytes(info.publisher_gid.data),
                      SEQUENCE_NUMBER: int(info.publication_sequence_number),
                      'source_timestamp': int(info.source_timestamp),
                      RECEIVED_TIMESTAMP: int(info.received_timestamp)}

    async def execute(self, taken: tuple[bytes, dict[str, Any]] | None) -> None:
        """Deserialize and call the callback."""
        if taken is None:
            return
        data, info = taken
        self._callback(data if self._raw else deserialize_message(data, self._type), info)
