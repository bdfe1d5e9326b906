"""Reading and writing rosbag2 (sqlite3 and mcap) with `rosbags`, vision_msgs included."""
import functools
import glob
import os
import pathlib
import sys
from typing import Dict, Iterable, Iterator, List, Optional, Tuple

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_types_from_msg, get_typestore, Stores

STORAGES = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}
IMAGE = 'sensor_msgs/msg/Image'
COMPRESSED = 'sensor_msgs/msg/CompressedImage'
CAMERA_INFO = 'sensor_msgs/msg/CameraInfo'
DETECTION = 'vision_msgs/msg/Detection2D'
DIAGNOSTICS = 'diagnostic_msgs/msg/DiagnosticArray'


class BagError(ValueError):
    """A bag is missing, empty, truncated or lacks a topic; the message names the bag and topic."""


def _vision_msgs_definitions() -> List[str]:
    """Folders that may hold vision_msgs' .msg files: the installed package first, then this checkout."""
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory('vision_msgs'), 'msg'))
    except (ImportError, LookupError, OSError):
        pass
    candidates.append(os.path.join(sys.prefix, 'share', 'vision_msgs', 'msg'))
    candidates.append(str(pathlib.Path(__file__).resolve().parent.parent / 'msg' / 'vision_msgs' / 'msg'))
    return [c for c in candidates if glob.glob(os.path.join(c, '*.msg'))]


@functools.lru_cache(maxsize=1)
def typestore():
    """ROS 2 Jazzy's message types plus vision_msgs, for (de)serialising bag messages."""
    store = get_typestore(Stores.ROS2_JAZZY)
    folders = _vision_msgs_definitions()
    if not folders:
        raise BagError('vision_msgs message definitions not found (is vision_msgs installed?)')
    types = {}
    for path in sorted(glob.glob(os.path.join(folders[0], '*.msg'))):
        name = f'vision_msgs/msg/{pathlib.Path(path).stem}'
        types.update(get_types_from_msg(pathlib.Path(path).read_text(), name))
    store.register(types)
    return store


_NUMPY_TYPES = {'bool': 'bool', 'byte': 'uint8', 'char': 'uint8', 'int8': 'int8', 'uint8': 'uint8',
                'int16': 'int16', 'uint16': 'uint16', 'int32': 'int32', 'uint32': 'uint32', 'int64': 'int64',
                'uint64': 'uint64', 'float32': 'float32', 'float64': 'float64'}


def _default(node_type, spec):
    import numpy as np
    kind = node_type.name
    if kind == 'BASE':
        name = spec[0]
        return '' if name == 'string' else False if name == 'bool' else 0.0 if name.startswith('float') else 0
    if kind == 'NAME':
        return build(spec)
    (inner_type, inner_spec), length = spec
    if inner_type.name == 'BASE' and inner_spec[0] in _NUMPY_TYPES:
        return np.zeros(length if kind == 'ARRAY' else 0, dtype=_NUMPY_TYPES[inner_spec[0]])
    return [_default(inner_type, inner_spec) for _ in range(length if kind == 'ARRAY' else 0)]


def build(msgtype: str, **fields):
    """Build a rosbags message of `msgtype`, every field defaulted (zeros, empty) unless given."""
    store = typestore()
    values = {name: fields[name] if name in fields else _default(*definition)
              for name, definition in store.fielddefs[msgtype][1]}
    return store.types[msgtype](**values)


class BagWriter:
    """Writes messages (rosbags objects or raw CDR) to a new bag; use as a context manager."""

    def __init__(self, path: str, storage: str = 'sqlite3') -> None:
        if storage not in STORAGES:
            raise BagError(f'storage {storage!r} unknown: use one of {", ".join(STORAGES)}')
        if os.path.exists(path):
            raise BagError(f'{path}: already exists (rosbag2 will not overwrite a bag)')
        self.path = path
        self._writer = Writer(path, version=9, storage_plugin=STORAGES[storage])
        self._connections: Dict[str, object] = {}
        self.store = typestore()

    def __enter__(self) -> 'BagWriter':
        self._writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self._writer.close()

    def _connection(self, topic: str, msgtype: str):
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=self.store)
        return self._connections[topic]

    def write(self, topic: str, msg, time_ns: int) -> None:
        """Serialise and write a rosbags message object."""
        data = self.store.serialize_cdr(msg, msg.__msgtype__)
        self._writer.write(self._connection(topic, msg.__msgtype__), time_ns, data)

    def write_raw(self, topic: str, msgtype: str, data: bytes, time_ns: int) -> None:
        """Write already serialised (CDR) message bytes, as rclpy's raw subscriptions deliver them."""
        self._writer.write(self._connection(topic, msgtype), time_ns, bytes(data))


def open_reader(path: str) -> Reader:
    """Open a bag for reading; BagError says why it cannot be read."""
    if not os.path.exists(path):
        raise BagError(f'{path}: bag not found')
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises several types for damaged bags
        raise BagError(f'{path}: unreadable bag ({type(exc).__name__}: {exc})') from None
    return reader


def topics(path: str) -> Dict[str, Tuple[str, int]]:
    """Topic -> (message type, message count) of a bag."""
    reader = open_reader(path)
    try:
        return {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
    finally:
        reader.close()


def read_messages(path: str, wanted: Iterable[str], required: Iterable[str] = ()
                  ) -> Iterator[Tuple[str, int, object, bytes]]:
    """(topic, log time ns, deserialised message, raw CDR) of the wanted topics, in log-time order.

    Raises BagError naming the bag when a required topic is absent or has no messages, or when the
    bag ends early (truncated file).
    """
    reader = open_reader(path)
    store = typestore()
    try:
        available = {c.topic: c for c in reader.connections}
        for topic in required:
            if topic not in available or available[topic].msgcount == 0:
                found = ', '.join(sorted(available)) or 'none'
                raise BagError(f'{path}: no messages on {topic} (topics in the bag: {found})')
        connections = [available[t] for t in wanted if t in available]
        try:
            for connection, time_ns, raw in reader.messages(connections=connections):
                yield connection.topic, time_ns, store.deserialize_cdr(raw, connection.msgtype), raw
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f'{path}: damaged bag ({type(exc).__name__}: {exc})') from None
    finally:
        reader.close()


def stamp_ns(msg) -> int:
    """header.stamp of a rosbags message in nanoseconds."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def detection_box(msg) -> Optional[Tuple[float, float, float, float]]:
    """x, y, w, h of a Detection2D, or None when it has no size (no target)."""
    b = msg.bbox
    if b.size_x <= 0 or b.size_y <= 0:
        return None
    return (b.center.position.x - b.size_x / 2, b.center.position.y - b.size_y / 2, b.size_x, b.size_y)
