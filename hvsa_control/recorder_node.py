"""Record topics to a rosbag2 bag without deserializing them (console script ``hvsa_recorder``).

The node subscribes *raw* (``raw=True``): every callback gets the CDR bytes exactly as they came
off the wire and writes them to the bag unchanged, so recording costs no (de)serialization.

Parameters (all read-only: they are read once at start):

``output`` (string, default ``''``)
    Bag directory to create. ``''`` means ``bags/hvsa_<YYYYmmdd-HHMMSS>`` under the current
    working directory (local time). A path that exists already (directory or file) is refused:
    the recorder never overwrites or appends, and creates nothing in that case.
``storage`` (string, default ``'mcap'``)
    ``'mcap'`` or ``'sqlite3'``.
``topics`` (string array, default every topic of :data:`hvsa_control.topics.MESSAGE_TYPES`
    plus ``/clock``)
    Each entry is ``name`` or ``name:pkg/msg/Type``. Names are resolved like any ROS topic name,
    relative to the node's namespace and through remappings, so ``--ros-args -r __ns:=/hvsa``
    records ``/hvsa/link/joint_states`` and so on. A bare name must be an hvsa topic (its type
    comes from ``MESSAGE_TYPES``); any other topic needs its type, e.g.
    ``/clock:rosgraph_msgs/msg/Clock``. ``/clock`` is in the default list because a bag of a
    simulated run is only replayable in sim time with it; if nothing publishes ``/clock`` its
    connection simply stays empty.
``executor`` (string, default ``'events'``)
    ``'events'`` (``rclpy.experimental.EventsExecutor``) or ``'single_threaded'``
    (``rclpy.executors.SingleThreadedExecutor``). If the events executor cannot be built the
    recorder falls back to the single-threaded one and says so.

Timestamps: each message is stamped with the time its callback runs, read from the node's clock
(``Node.get_clock()``, ROS time): system time normally, ``/clock`` time with
``use_sim_time:=true`` (0 until the first ``/clock`` message arrives). The message's own header
is not used.

QoS of every subscription: reliable, volatile, keep-last with depth :data:`QUEUE_DEPTH` (1000
messages, i.e. 1 s of a 1 kHz topic), so a burst or a slow disk write does not drop samples in
the reader. A volatile reader matches volatile and transient-local writers; a best-effort
publisher does not match a reliable reader and is *not* recorded -- the recorder logs a warning
naming the topic when it sees one. Exception: the topics in :data:`BEST_EFFORT_TOPICS`
(``/clock``) are read best-effort, because clock publishers commonly publish best-effort
(rclcpp's ``ClockQoS``, ``ros2 bag play --clock``) and a best-effort reader matches both kinds.

Stopping: SIGINT and SIGTERM both set a flag (rclpy's own signal handlers are not installed, so
no KeyboardInterrupt can land inside a half-done write); the spin loop sees it within
:data:`POLL_PERIOD` s, drains what the middleware has already received (until it has been quiet
for :data:`DRAIN_QUIET_SPINS` spins of :data:`DRAIN_SPIN_TIMEOUT` s, at most
:data:`DRAIN_LIMIT` s), then closes the writer, which writes the MCAP footer or commits the
sqlite3 transaction and writes ``metadata.yaml``. Further signals while stopping are ignored.
A bag that is not closed is not usable (sqlite3 keeps no message, MCAP has no footer), so
SIGKILL loses the recording.

Exit codes: 0 after a clean stop, :data:`EXIT_CONFIG` (2) when a parameter is refused (nothing
is created then); anything unexpected raises (exit code 1).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
import importlib
import json
from pathlib import Path
import re
import signal
import sys
import time
from types import FrameType
from typing import Final, Protocol

from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.event_handler import QoSRequestedIncompatibleQoSInfo
from rclpy.event_handler import QoSSubscriptionMatchedInfo
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.exceptions import InvalidParameterValueException
from rclpy.exceptions import InvalidTopicNameException
from rclpy.executors import ExternalShutdownException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer
from rosbags.rosbag2 import WriterError
from rosbags.typesys import get_typestore
from rosbags.typesys import Stores
from rosbags.typesys.store import Typestore

from hvsa_control import topics
from hvsa_control.errors import ConfigError
from hvsa_control.ros_io import security_available

#: Default node name.
NODE_NAME: Final = topics.RECORDER_NODE

#: rosbag2 metadata version written; 9 is what Jazzy's rosbag2 writes and the newest rosbags
#: 0.11 supports.
BAG_VERSION: Final = Writer.VERSION_LATEST

#: Allowed values of the ``storage`` parameter.
STORAGE_PLUGINS: Final[Mapping[str, StoragePlugin]] = {
    'mcap': StoragePlugin.MCAP,
    'sqlite3': StoragePlugin.SQLITE3,
}

#: Allowed values of the ``executor`` parameter.
EXECUTORS: Final = ('events', 'single_threaded')

#: Extra entry of the default ``topics`` list: the simulator's clock (absolute, never
#: namespaced).
CLOCK_ENTRY: Final = '/clock:rosgraph_msgs/msg/Clock'

#: Resolved topics read best-effort instead of reliable (see the module docstring).
BEST_EFFORT_TOPICS: Final = frozenset({'/clock'})

#: Reader queue depth of every subscription (messages).
QUEUE_DEPTH: Final = 1000

#: Longest wait of one spin while recording (s): how late a signal can be noticed.
POLL_PERIOD: Final = 0.1

#: Timeout of one spin while draining (s).
DRAIN_SPIN_TIMEOUT: Final = 0.05

#: Draining ends after this many consecutive spins that wrote nothing.
DRAIN_QUIET_SPINS: Final = 3

#: Draining ends after this long even if messages keep coming (s).
DRAIN_LIMIT: Final = 2.0

#: Exit code for a refused parameter.
EXIT_CONFIG: Final = 2

#: Typestore whose message definitions and RIHS01 hashes go into the bag.
TYPESTORE_NAME: Final = Stores.ROS2_JAZZY

_MSGTYPE_RE: Final = re.compile(r'^[A-Za-z][A-Za-z0-9_]*/msg/[A-Z][A-Za-z0-9]*$')


@dataclass(frozen=True)
class TopicEntry:
    """One entry of the ``topics`` parameter.

    Attributes:
        name: topic name as given (relative, absolute or ``~``-prefixed); resolved by the node.
        msgtype: ``pkg/msg/Type``, or ``None`` for a bare name whose type comes from
            :data:`hvsa_control.topics.MESSAGE_TYPES`.
    """

    name: str
    msgtype: str | None


def default_topics() -> list[str]:
    """Return the default ``topics`` parameter: every hvsa topic (relative) and ``/clock``."""
    return [*topics.MESSAGE_TYPES, CLOCK_ENTRY]


def parse_topic_entry(entry: str) -> TopicEntry:
    """Split one ``topics`` entry, ``name`` or ``name:pkg/msg/Type``.

    Raises:
        ConfigError: the entry is empty or its type is not of the form ``pkg/msg/Type``.
    """
    name, sep, msgtype = entry.strip().rpartition(':')
    if not sep:
        name, msgtype = msgtype, ''
    name = name.strip()
    msgtype = msgtype.strip()
    if not name:
        raise ConfigError('topics', f'entry {entry!r} has no topic name; use name or name:type')
    if sep and not _MSGTYPE_RE.match(msgtype):
        raise ConfigError(
            'topics',
            f'entry {entry!r}: type {msgtype!r} is not of the form pkg/msg/Type, '
            'e.g. /clock:rosgraph_msgs/msg/Clock',
        )
    return TopicEntry(name, msgtype or None)


def storage_plugin(value: str) -> StoragePlugin:
    """Return the rosbags storage plugin for a ``storage`` parameter value.

    Raises:
        ConfigError: ``value`` is not one of :data:`STORAGE_PLUGINS`.
    """
    try:
        return STORAGE_PLUGINS[value]
    except KeyError:
        allowed = ', '.join(repr(x) for x in STORAGE_PLUGINS)
        raise ConfigError('storage', f'got {value!r}; allowed values: {allowed}') from None


def output_path(value: str, now: datetime) -> Path:
    """Return the bag directory for an ``output`` parameter value, refusing existing paths.

    Args:
        value: the parameter; ``''`` selects ``bags/hvsa_<YYYYmmdd-HHMMSS>`` in the cwd.
        now: local time used for the default name.

    Raises:
        ConfigError: the path exists already.
    """
    path = Path(value) if value else Path('bags') / f'hvsa_{now:%Y%m%d-%H%M%S}'
    path = path.expanduser().absolute()
    if path.exists() or path.is_symlink():
        raise ConfigError(
            'output',
            f'{path} exists already; the recorder never overwrites or appends, '
            'choose a new directory',
        )
    return path


def message_class(msgtype: str) -> type:
    """Import the rclpy message class for ``pkg/msg/Type``.

    Raises:
        ConfigError: the package or the type cannot be imported.
    """
    package, _, name = msgtype.split('/')
    try:
        module = importlib.import_module(f'{package}.msg')
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise ConfigError(
            'topics', f'message type {msgtype} cannot be imported as {package}.msg.{name}; '
            'install its Python package or fix the type name',
        ) from None


class _Executor(Protocol):
    """What the recorder needs of an executor (rclpy's and the events executor)."""

    def add_node(self, node: Node) -> object: ...

    def spin_once(self, timeout_sec: float | None = None) -> None: ...

    def shutdown(self, timeout_sec: float | None = None) -> bool: ...


def make_executor(kind: str, node: Node) -> tuple[_Executor, str]:
    """Build the executor named by the ``executor`` parameter and add ``node`` to it.

    Returns:
        The executor and the name of the one actually built (``'single_threaded'`` when the
        events executor was asked for but cannot be built here).
    """
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor

            executor: _Executor = EventsExecutor(context=node.context)
        except (ImportError, AttributeError, RuntimeError) as error:
            node.get_logger().warning(
                f'EventsExecutor unavailable ({error}); using SingleThreadedExecutor')
        else:
            executor.add_node(node)
            return executor, kind
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    return executor, 'single_threaded'


class StopRequest:
    """SIGINT/SIGTERM handler that only records the request; the spin loop acts on it.

    Only setting a flag in the handler keeps the writer consistent: a Python exception raised
    at an arbitrary bytecode (what rclpy's SIGINT handling does) could land in the middle of a
    write.
    """

    def __init__(self) -> None:
        self.signal_name: str | None = None
        self._previous: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        """Whether a stop signal arrived."""
        return self.signal_name is not None

    def install(self) -> None:
        """Install the handler for SIGINT and SIGTERM (main thread only)."""
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous[signum] = signal.signal(signum, self._handle)

    def restore(self) -> None:
        """Put the previous handlers back."""
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)  # type: ignore[arg-type]
        self._previous.clear()

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.signal_name is None:
            self.signal_name = signal.Signals(signum).name


class Recorder(Node):
    """Node writing the raw messages of a list of topics to one rosbag2 bag.

    Construction declares and checks every parameter but creates nothing on disk;
    :meth:`open_bag` creates the bag and subscribes; :meth:`close_bag` finishes it.
    """

    def __init__(self, *, node_name: str = NODE_NAME, now: datetime | None = None) -> None:
        """Declare the parameters and validate them.

        Args:
            node_name: default node name (``__node`` remapping still applies).
            now: local time for the default output name; the current time if ``None``.

        Raises:
            ConfigError: a parameter is refused.
        """
        super().__init__(node_name)
        output = self._declare_string(
            'output', '',
            'Bag directory to create; must not exist. Empty: bags/hvsa_<YYYYmmdd-HHMMSS> in '
            'the working directory.')
        storage = self._declare_string(
            'storage', 'mcap', 'Bag storage plugin: mcap or sqlite3.')
        entries = self._declare_string_array(
            'topics', default_topics(),
            'Topics to record, each name or name:pkg/msg/Type, resolved in the node namespace. '
            'Bare names must be hvsa topics. Default: every hvsa topic and /clock.')
        executor = self._declare_string(
            'executor', 'events',
            'Executor: events (rclpy.experimental.EventsExecutor) or single_threaded.')

        scenario = self._declare_string(
            'scenario', '',
            'Scenario of the recorded run (shipped name or file). Stored in metadata.yaml '
            'custom_data, so hvsa_analyze knows the run, its law and its analysis windows.')
        label = self._declare_string(
            'label', '', 'Name of the run in analysis tables; default: the scenario name.')
        self.custom_data = {'hvsa.source': 'ros'}
        if scenario:
            self.custom_data.update(scenario_custom_data(scenario, label))
        elif label:
            self.custom_data['hvsa.scenario'] = label

        self.storage_plugin = storage_plugin(storage)
        self.storage_name = storage
        if executor not in EXECUTORS:
            allowed = ', '.join(repr(x) for x in EXECUTORS)
            raise ConfigError('executor', f'got {executor!r}; allowed values: {allowed}')
        self.executor_kind = executor
        self.typestore: Typestore = get_typestore(TYPESTORE_NAME)
        self.topics = self._resolve_topics(entries)
        self.path = output_path(output, now or datetime.now())

        self._writer: Writer | None = None
        self._connections: dict[str, Connection] = {}
        self.counts: dict[str, int] = {name: 0 for name in self.topics}
        self.written = 0

    def _declare_string(self, name: str, default: str, description: str) -> str:
        value = self._declare(name, default, description)
        if not isinstance(value, str):
            raise ConfigError(name, f'must be a string, got {value!r}')
        return value

    def _declare_string_array(
        self, name: str, default: list[str], description: str,
    ) -> list[str]:
        value = self._declare(name, default, description)
        if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
            raise ConfigError(name, f'must be a list of strings, got {value!r}')
        return value

    def _declare(self, name: str, default: object, description: str) -> object:
        descriptor = ParameterDescriptor(description=description, read_only=True)
        try:
            return self.declare_parameter(name, default, descriptor).value
        except (InvalidParameterTypeException, InvalidParameterValueException) as error:
            raise ConfigError(name, f'has the wrong type or value ({error})') from None

    def _resolve_topics(self, entries: Sequence[str]) -> dict[str, str]:
        """Return ``{absolute topic: pkg/msg/Type}`` for the ``topics`` parameter.

        Raises:
            ConfigError: an entry is malformed, unknown, its type is not importable or not in
                the typestore, or two entries name the same topic.
        """
        if not entries:
            raise ConfigError('topics', 'is empty; give at least one topic to record')
        known = {self._resolve(name): msgtype for name, msgtype in topics.MESSAGE_TYPES.items()}
        resolved: dict[str, str] = {}
        for entry in entries:
            parsed = parse_topic_entry(entry)
            name = self._resolve(parsed.name)
            msgtype = parsed.msgtype or known.get(name)
            if msgtype is None:
                raise ConfigError(
                    'topics',
                    f'{parsed.name!r} (resolved {name}) is not an hvsa topic; '
                    f'give its type as {parsed.name}:pkg/msg/Type',
                )
            if name in resolved:
                raise ConfigError('topics', f'{name} is listed twice')
            if msgtype not in self.typestore.fielddefs:
                raise ConfigError(
                    'topics',
                    f'type {msgtype} of {name} is not in the rosbags {TYPESTORE_NAME.value} '
                    'typestore, so its definition cannot go into the bag',
                )
            message_class(msgtype)
            resolved[name] = msgtype
        return resolved

    def _resolve(self, name: str) -> str:
        try:
            return self.resolve_topic_name(name)
        except InvalidTopicNameException as error:
            raise ConfigError('topics', f'{name!r} is not a valid topic name: {error}') from None

    def open_bag(self) -> None:
        """Create the bag, add one connection per topic and subscribe.

        Raises:
            ConfigError: the output directory appeared since the parameters were checked.
        """
        try:
            writer = Writer(self.path, version=BAG_VERSION, storage_plugin=self.storage_plugin)
            writer.open()
        except WriterError as error:
            raise ConfigError('output', str(error)) from None
        self._writer = writer
        for name, msgtype in self.topics.items():
            connection = writer.add_connection(name, msgtype, typestore=self.typestore)
            self._connections[name] = connection
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST,
                depth=QUEUE_DEPTH,
                reliability=(ReliabilityPolicy.BEST_EFFORT if name in BEST_EFFORT_TOPICS
                             else ReliabilityPolicy.RELIABLE),
                durability=DurabilityPolicy.VOLATILE,
            )
            self.create_subscription(
                message_class(msgtype), name, self._make_callback(connection), qos, raw=True,
                event_callbacks=SubscriptionEventCallbacks(
                    incompatible_qos=self._make_incompatible_callback(name),
                    matched=self._make_matched_callback(name),
                ),
            )
        self.get_logger().info(
            f'recording {len(self.topics)} topics to {self.path} ({self.storage_name}, '
            f'rosbag2 v{BAG_VERSION}): '
            + ', '.join(f'{name} [{msgtype}]' for name, msgtype in self.topics.items()))

    def _make_callback(self, connection: Connection) -> Callable[[bytes], None]:
        writer = self._writer
        assert writer is not None
        clock = self.get_clock()
        counts = self.counts
        topic = connection.topic

        def on_message(data: bytes) -> None:
            # Stamp: receive time on the node clock (ns); sim time with use_sim_time.
            if self._writer is None:
                return
            writer.write(connection, clock.now().nanoseconds, data)
            counts[topic] += 1
            self.written += 1

        return on_message

    def _make_incompatible_callback(
        self, topic: str,
    ) -> Callable[[QoSRequestedIncompatibleQoSInfo], None]:
        def on_incompatible(info: QoSRequestedIncompatibleQoSInfo) -> None:
            self.get_logger().warning(
                f'a publisher on {topic} offers QoS incompatible with this reader '
                f'(policy id {info.last_policy_kind}); its messages are NOT recorded')

        return on_incompatible

    def _make_matched_callback(self, topic: str) -> Callable[[QoSSubscriptionMatchedInfo], None]:
        def on_matched(info: QoSSubscriptionMatchedInfo) -> None:
            self.get_logger().info(
                f'matched publishers on {topic}: {info.current_count} '
                f'(change {info.current_count_change:+d})')

        return on_matched

    def close_bag(self) -> None:
        """Finish the bag (footer or commit, ``metadata.yaml``) and log the counts per topic.

        Safe to call more than once and before :meth:`open_bag`.
        """
        writer, self._writer = self._writer, None
        if writer is None:
            return
        for key, value in self.custom_data.items():
            writer.set_custom_data(key, value)
        writer.close()
        per_topic = ', '.join(f'{name}: {count}' for name, count in self.counts.items())
        self.get_logger().info(
            f'wrote {self.written} messages to {self.path}; per topic: {per_topic}')


def scenario_custom_data(scenario: str, label: str = '') -> dict[str, str]:
    """The metadata an offline bag of ``scenario`` carries (see hvsa_sim.runner.write_bag).

    Raises:
        ConfigError: the scenario cannot be loaded.
    """
    from hvsa_control.errors import HvsaError
    from hvsa_sim.scenario import load_scenario

    try:
        loaded = load_scenario(scenario)
    except HvsaError as error:
        raise ConfigError('scenario', str(error)) from None
    return {'hvsa.scenario': label or loaded.name, 'hvsa.law': loaded.controller.law,
            'hvsa.scenario_yaml': json.dumps(loaded.to_mapping())}


def drain(executor: _Executor, recorder: Recorder) -> None:
    """Spin until the middleware has handed over everything it received.

    Ends after :data:`DRAIN_QUIET_SPINS` consecutive spins that wrote nothing, or after
    :data:`DRAIN_LIMIT` s if publishers keep sending.
    """
    deadline = time.monotonic() + DRAIN_LIMIT
    quiet = 0
    while quiet < DRAIN_QUIET_SPINS and time.monotonic() < deadline:
        before = recorder.written
        executor.spin_once(timeout_sec=DRAIN_SPIN_TIMEOUT)
        quiet = quiet + 1 if recorder.written == before else 0


def main(args: list[str] | None = None) -> int:
    """Run the recorder until SIGINT or SIGTERM; return the process exit code."""
    if not security_available(NODE_NAME):
        return EXIT_CONFIG
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest()
    stop.install()
    recorder: Recorder | None = None
    executor: _Executor | None = None
    exit_code = 0
    try:
        recorder = Recorder()
        recorder.open_bag()
        executor, kind = make_executor(recorder.executor_kind, recorder)
        recorder.get_logger().info(f'executor: {kind}; stop with SIGINT or SIGTERM')
        while not stop.requested and recorder.context.ok():
            executor.spin_once(timeout_sec=POLL_PERIOD)
        reason = stop.signal_name or 'context shut down'
        recorder.get_logger().info(f'{reason}: draining, closing the bag')
        drain(executor, recorder)
    except ConfigError as error:
        rclpy.logging.get_logger(NODE_NAME).error(f'refused parameter {error}')
        exit_code = EXIT_CONFIG
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if recorder is not None:
            recorder.close_bag()
            if executor is not None:
                executor.shutdown(timeout_sec=1.0)
            recorder.destroy_node()
        rclpy.try_shutdown()
        stop.restore()
    return exit_code


if __name__ == '__main__':
    sys.exit(main())
