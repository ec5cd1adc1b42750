#!/usr/bin/env python3
"""belief_client.py - read the wheretomap belief and rover path live, from Python.

A client in another language: it joins the iceoryx2 domain of a running
process set through iceoryx2's Python bindings (PyPI ``iceoryx2==0.10.0``), subscribes to

* ``wheretomap/belief`` - a slice of ``Cell {mean: f32, var: f32, corr_sd: f32}`` with the
  ``BeliefHeader`` user header (docs/ipc-layout.md), and
* ``wheretomap/rover_path`` - a fixed-size ``RoverPath``,

sleeps in an iceoryx2 WaitSet on the two paired event services (no busy polling) until it
holds the newest belief and a rover path and nothing new has arrived for ``--settle``
seconds, and prints one JSON object::

    {"domain": ..., "belief_seq": ..., "source_measurement_seq": ..., "width": ...,
     "height": ..., "fingerprint": "<sha256 hex>", "rover_path_seq": ...,
     "rover_path_len": ..., "rover_j": ..., ...}

``fingerprint`` is the belief fingerprint: SHA-256 over the cells in index order, the fields
of each cell interleaved (``mean``, ``var``, ``corr_sd``), little-endian IEEE-754 f32 -
exactly the bytes of the shared-memory slice on a little-endian machine, so it is hashed
straight out of shared memory without a copy into Python objects.

With ``--next-seq`` it first asks map-fusion which measurement seq it expects next, as a
new copter would (docs/ipc-layout.md, "Measurement sequence"): it sends a ``CopterMeasurement``
with ``seq = 0`` on ``wheretomap/measurements`` and reads the READY answer on
``wheretomap/measurement_ack``; the JSON then has ``"next_seq"``. ``--describe`` prints the
client's layouts and QoS as JSON and exits (the Rust tests compare them with the code).

Usage::

    python3 tools/belief_client.py --domain NAME [--timeout 20] [--settle 0.5] [--next-seq]
    python3 tools/belief_client.py --describe

A late subscriber receives a service's history sample only when the publisher next updates
its connections: map-fusion does so on every heartbeat (100 ms), so the current belief arrives
at once, but rover-nav only when it publishes its next path (after the next fused or
predicted belief, e.g. ``wheretomap inject --domain NAME --at X,Y,Z``). Until then the client
waits (up to ``--timeout``).

Exit status: 0 on success, 1 on a timeout or a protocol error (message on stderr), 2 on bad
arguments. With ``--ready`` it prints ``ready`` on stderr once both subscribers exist (tests
use it to know when the client can see new samples).

Keep the layouts and QoS in step with shared/ipc (payload.rs, services.rs): iceoryx2 compares
the type names, sizes and alignments below with the Rust ``#[type_name]``s when the service
is opened, and the QoS asked for must not exceed what the creator (the supervisor) set.
"""

from __future__ import annotations

import argparse
import ctypes
import hashlib
import json
import os
import re
import struct
import sys
import time

try:
    import iceoryx2 as iox2
except ImportError as e:  # pragma: no cover - depends on the environment
    sys.exit(f"belief_client: cannot import iceoryx2 ({e}); pip install iceoryx2==0.10.0")

# ---------------------------------------------------------------------------------------------
# Payload layouts (docs/ipc-layout.md). Every type_name() is the Rust #[type_name].
# ---------------------------------------------------------------------------------------------

#: ``wtm_ipc::MAX_PATH_CELLS``: capacity of ``RoverPath.cells``.
MAX_PATH_CELLS = 8192


class Cell(ctypes.Structure):
    """One belief cell, ``wheretomap::belief::Cell::v2`` (12 B, align 4): the mean and variance
    of the cell's localizability index and ``corr_sd``, the share of its standard deviation
    that is correlated with the neighbours' errors."""

    _fields_ = [("mean", ctypes.c_float), ("var", ctypes.c_float), ("corr_sd", ctypes.c_float)]

    @staticmethod
    def type_name() -> str:
        return "wheretomap::belief::Cell::v2"


class BeliefHeader(ctypes.Structure):
    """User header of the belief slice, ``wheretomap::belief::BeliefHeader::v2`` (56 B, align 8)."""

    VERSION = 2
    _fields_ = [
        ("version", ctypes.c_uint32),
        ("predicted", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("source_measurement_seq", ctypes.c_uint64),
        ("plan_seq", ctypes.c_uint64),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("resolution_m", ctypes.c_float),
        ("origin_x_m", ctypes.c_float),
        ("origin_y_m", ctypes.c_float),
        ("_reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "wheretomap::belief::BeliefHeader::v2"


class RoverPath(ctypes.Structure):
    """The rover path, ``wheretomap::plan::RoverPath::v2`` (32,864 B, align 8)."""

    VERSION = 2
    _fields_ = [
        ("version", ctypes.c_uint32),
        ("predicted", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("belief_seq", ctypes.c_uint64),
        ("belief_plan_seq", ctypes.c_uint64),
        ("mean_m", ctypes.c_double),
        ("var", ctypes.c_double),
        ("var_plan", ctypes.c_double),
        ("j", ctypes.c_double),
        ("j_plan", ctypes.c_double),
        ("paper_j", ctypes.c_double),
        ("surrogate_j", ctypes.c_double),
        ("status", ctypes.c_uint32),
        ("len", ctypes.c_uint32),
        ("cells", ctypes.c_uint32 * MAX_PATH_CELLS),
    ]

    @staticmethod
    def type_name() -> str:
        return "wheretomap::plan::RoverPath::v2"


#: ``wtm_ipc::MAX_CELLS_PER_MEASUREMENT``: capacity of ``CopterMeasurement.cells``.
MAX_CELLS_PER_MEASUREMENT = 16384


class MeasuredCell(ctypes.Structure):
    """One reading, ``wheretomap::measurement::MeasuredCell::v1`` (12 B, align 4)."""

    _fields_ = [("index", ctypes.c_uint32), ("reading", ctypes.c_float), ("noise_var", ctypes.c_float)]

    @staticmethod
    def type_name() -> str:
        return "wheretomap::measurement::MeasuredCell::v1"


class CopterMeasurement(ctypes.Structure):
    """A copter image's readings, ``wheretomap::measurement::CopterMeasurement::v1``
    (196,648 B, align 8). ``seq = 0`` is a query for the next seq."""

    VERSION = 1
    _fields_ = [
        ("version", ctypes.c_uint32),
        ("camera_id", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("x_m", ctypes.c_float),
        ("y_m", ctypes.c_float),
        ("z_m", ctypes.c_float),
        ("yaw_rad", ctypes.c_float),
        ("noise_var", ctypes.c_float),
        ("cell_count", ctypes.c_uint32),
        ("cells", MeasuredCell * MAX_CELLS_PER_MEASUREMENT),
    ]

    @staticmethod
    def type_name() -> str:
        return "wheretomap::measurement::CopterMeasurement::v1"


class MeasurementAck(ctypes.Structure):
    """map-fusion's answer, ``wheretomap::measurement::MeasurementAck::v2`` (32 B, align 8)."""

    VERSION = 2
    #: ``AckStatus`` READY: map-fusion (re)started or answers a query; ``next_seq`` is current.
    READY = 5
    _fields_ = [
        ("version", ctypes.c_uint32),
        ("status", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("reason", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("next_seq", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "wheretomap::measurement::MeasurementAck::v2"


# The compile-time asserts of payload.rs, repeated: a mismatch would only show up as an
# "incompatible type" error when the service is opened.
assert ctypes.sizeof(Cell) == 12 and ctypes.alignment(Cell) == 4
assert ctypes.sizeof(BeliefHeader) == 56 and ctypes.alignment(BeliefHeader) == 8
assert ctypes.sizeof(RoverPath) == 32864 and ctypes.alignment(RoverPath) == 8
assert ctypes.sizeof(CopterMeasurement) == 196648 and ctypes.alignment(CopterMeasurement) == 8
assert ctypes.sizeof(MeasurementAck) == 32 and ctypes.alignment(MeasurementAck) == 8
assert sys.byteorder == "little", "the fingerprint hashes the raw little-endian f32 bytes"

# ---------------------------------------------------------------------------------------------
# Services and QoS (shared/ipc/src/services.rs). Values equal to the creator's: iceoryx2
# checks them as minimums when opening, so larger ones (its defaults: 8 subscribers...) fail.
# ---------------------------------------------------------------------------------------------

BELIEF = {
    "name": "wheretomap/belief",
    "history_size": 1,
    "subscriber_max_buffer_size": 1,
    "subscriber_max_borrowed_samples": 1,
    "max_publishers": 2,
    "max_subscribers": 5,
    "max_nodes": 16,
    "enable_safe_overflow": True,
}
ROVER_PATH = {
    "name": "wheretomap/rover_path",
    "history_size": 1,
    "subscriber_max_buffer_size": 16,
    "subscriber_max_borrowed_samples": 1,
    "max_publishers": 2,
    "max_subscribers": 4,
    "max_nodes": 16,
    "enable_safe_overflow": True,
}
MEASUREMENTS = {
    "name": "wheretomap/measurements",
    "history_size": 0,
    "subscriber_max_buffer_size": 16,
    "subscriber_max_borrowed_samples": 1,
    "max_publishers": 2,
    "max_subscribers": 2,
    "max_nodes": 16,
    "enable_safe_overflow": False,
}
MEASUREMENT_ACK = {
    "name": "wheretomap/measurement_ack",
    "history_size": 0,
    "subscriber_max_buffer_size": 64,
    "subscriber_max_borrowed_samples": 1,
    "max_publishers": 2,
    "max_subscribers": 4,
    "max_nodes": 16,
    "enable_safe_overflow": True,
}
#: ``wtm_ipc::EVENT_QOS`` of every paired event service.
EVENT_QOS = {"max_notifiers": 8, "max_listeners": 8, "max_nodes": 16}

#: ``wtm_ipc::validate_domain``: 1..=64 characters of [A-Za-z0-9_-].
DOMAIN_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class ClientError(Exception):
    """A failure worth a one-line message (timeout, bad payload, missing service)."""


def config_for_domain(domain: str):
    """The iceoryx2 config of ``domain``, as ``wtm_ipc::config_for_domain`` builds it:
    the defaults (not the global config file search) with ``global.prefix = "<domain>_"``."""
    if not DOMAIN_RE.match(domain):
        raise ClientError(f"invalid domain name {domain!r}: use 1..=64 characters of [A-Za-z0-9_-]")
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(domain + "_")
    return config


def open_pubsub(node, spec: dict, payload, header=None):
    """Opens (never creates: the supervisor owns the services) a publish-subscribe service."""
    builder = node.service_builder(iox2.ServiceName.new(spec["name"])).publish_subscribe(payload)
    if header is not None:
        builder = builder.user_header(header)
    return (
        builder.history_size(spec["history_size"])
        .subscriber_max_buffer_size(spec["subscriber_max_buffer_size"])
        .subscriber_max_borrowed_samples(spec["subscriber_max_borrowed_samples"])
        .max_publishers(spec["max_publishers"])
        .max_subscribers(spec["max_subscribers"])
        .max_nodes(spec["max_nodes"])
        .enable_safe_overflow(spec["enable_safe_overflow"])
        .open()
    )


def open_event(node, name: str):
    """Opens the event service paired with data service ``name`` (same name)."""
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .event()
        .max_notifiers(EVENT_QOS["max_notifiers"])
        .max_listeners(EVENT_QOS["max_listeners"])
        .max_nodes(EVENT_QOS["max_nodes"])
        .open()
    )


def retry_open(what: str, deadline: float, fn):
    """Calls ``fn`` until it succeeds or ``deadline`` passes (the set may still be starting)."""
    while True:
        try:
            return fn()
        except Exception as e:  # iceoryx2 raises its own *OpenError types
            if time.monotonic() >= deadline:
                raise ClientError(f"cannot open {what}: {e!r} (is the set running in this domain?)") from e
            time.sleep(0.1)


def wait_for_domain(domain: str, config, deadline: float) -> None:
    """Waits until the domain has a live node. Creating a node in a domain nobody uses would
    leave iceoryx2's 16-byte node-counter segment behind in /dev/shm (only the supervisor's
    shutdown cleanup removes it); listing nodes creates nothing."""
    while True:
        if any(type(state).__name__ == "Alive" for state in iox2.Node.list(iox2.ServiceType.Ipc, config)):
            return
        if time.monotonic() >= deadline:
            raise ClientError(f"no process runs in domain {domain} (start the set: wheretomap launch --serve)")
        time.sleep(0.1)


def describe() -> dict:
    """The client's payload layouts and QoS, for comparison with the Rust code."""

    def layout(t) -> dict:
        return {
            "type_name": t.type_name(),
            "size": ctypes.sizeof(t),
            "align": ctypes.alignment(t),
            "fields": [[name, getattr(t, name).offset, getattr(t, name).size] for name, _ in t._fields_],
        }

    types = [Cell, BeliefHeader, RoverPath, MeasuredCell, CopterMeasurement, MeasurementAck]
    return {
        "types": {t.__name__: layout(t) for t in types},
        "qos": {q["name"]: q for q in (BELIEF, ROVER_PATH, MEASUREMENTS, MEASUREMENT_ACK)},
        "event_qos": EVENT_QOS,
    }


def ask_next_seq(node, deadline: float) -> int:
    """Asks map-fusion for the seq it expects next: a ``CopterMeasurement`` with ``seq = 0``
    (only ``version`` is read), answered READY with ``next_seq``. Zeroes the loaned sample in
    place (196 KB) rather than building it in Python."""
    m_service = retry_open(
        MEASUREMENTS["name"], deadline, lambda: open_pubsub(node, MEASUREMENTS, CopterMeasurement)
    )
    a_service = retry_open(
        MEASUREMENT_ACK["name"], deadline, lambda: open_pubsub(node, MEASUREMENT_ACK, MeasurementAck)
    )
    m_event = retry_open(MEASUREMENTS["name"] + " (event)", deadline, lambda: open_event(node, MEASUREMENTS["name"]))
    acks = a_service.subscriber_builder().create()
    publisher = m_service.publisher_builder().create()
    notifier = m_event.notifier_builder().create()
    last_query = 0.0
    while True:
        while (sample := acks.receive()) is not None:
            ack = sample.payload().contents
            ready = ack.version == MeasurementAck.VERSION and ack.status == MeasurementAck.READY
            next_seq = ack.next_seq
            sample.delete()
            if ready:
                return next_seq
        now = time.monotonic()
        if now >= deadline:
            raise ClientError("map-fusion did not answer the next-seq query (READY)")
        if now - last_query >= 0.2:
            uninit = publisher.loan_uninit()
            ctypes.memset(uninit.payload_ptr, 0, ctypes.sizeof(CopterMeasurement))
            query = CopterMeasurement.from_address(uninit.payload_ptr)
            query.version = CopterMeasurement.VERSION
            query.seq = 0
            uninit.assume_init().send()
            notifier.notify()
            last_query = now
        time.sleep(0.02)


def read_belief(sample) -> dict:
    """Checks a belief sample and returns its header fields and fingerprint, read in place."""
    h = sample.user_header().contents
    if h.version != BeliefHeader.VERSION:
        raise ClientError(f"belief payload version {h.version}, expected {BeliefHeader.VERSION}")
    n = h.width * h.height
    # iceoryx2 0.10's Python Slice length is the payload size in bytes, not elements (see
    # docs/iceoryx2-notes.md); the header's number_of_elements is the element count.
    elements = sample.header.number_of_elements
    if elements != n:
        raise ClientError(f"belief slice has {elements} cells, header says {h.width} x {h.height}")
    # A zero-copy view of the cells in shared memory; hashlib reads it through the buffer
    # protocol, so 5 MB are hashed without being copied.
    view = (ctypes.c_uint8 * (n * ctypes.sizeof(Cell))).from_address(sample.payload_ptr)
    fingerprint = hashlib.sha256(memoryview(view)).hexdigest()
    return {
        "belief_seq": h.seq,
        "source_measurement_seq": h.source_measurement_seq,
        "width": h.width,
        "height": h.height,
        "fingerprint": fingerprint,
    }


def read_path(sample) -> dict:
    """Checks a rover-path sample and returns its figures."""
    p = sample.payload().contents
    if p.version != RoverPath.VERSION:
        raise ClientError(f"rover path payload version {p.version}, expected {RoverPath.VERSION}")
    n = min(p.len, MAX_PATH_CELLS)
    costs = {
        "mean_m": p.mean_m,
        "var": p.var,
        "var_plan": p.var_plan,
        "j": p.j,
        "j_plan": p.j_plan,
        "paper_j": p.paper_j,
        "surrogate_j": p.surrogate_j,
    }
    return {
        "rover_path_seq": p.seq,
        "rover_path_len": p.len,
        "rover_j": p.j,
        "rover_mean_m": p.mean_m,
        "rover_var": p.var,
        "rover_var_plan": p.var_plan,
        "rover_j_plan": p.j_plan,
        "rover_paper_j": p.paper_j,
        "rover_surrogate_j": p.surrogate_j,
        # The same figures as the f64 bit patterns (a decimal in JSON need not parse back to
        # the same double in every reader).
        "rover_cost_bits": {k: struct.unpack("<Q", struct.pack("<d", v))[0] for k, v in costs.items()},
        "rover_path_belief_seq": p.belief_seq,
        "rover_path_predicted": bool(p.predicted),
        "rover_path_status": p.status,
        "rover_path_start": p.cells[0] if n else None,
        "rover_path_goal": p.cells[n - 1] if n else None,
    }


def run(domain: str, timeout: float, settle: float, ready: bool, next_seq: bool = False) -> dict:
    """Connects, waits for the newest belief and a rover path, returns the JSON object."""
    deadline = time.monotonic() + timeout
    config = config_for_domain(domain)
    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    wait_for_domain(domain, config, deadline)
    node = (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(f"belief-client-{os.getpid()}"))
        .config(config)
        .create(iox2.ServiceType.Ipc)
    )
    asked = {"next_seq": ask_next_seq(node, deadline)} if next_seq else {}
    belief_service = retry_open(
        BELIEF["name"], deadline, lambda: open_pubsub(node, BELIEF, iox2.Slice[Cell], BeliefHeader)
    )
    path_service = retry_open(ROVER_PATH["name"], deadline, lambda: open_pubsub(node, ROVER_PATH, RoverPath))
    belief_event = retry_open(BELIEF["name"] + " (event)", deadline, lambda: open_event(node, BELIEF["name"]))
    path_event = retry_open(ROVER_PATH["name"] + " (event)", deadline, lambda: open_event(node, ROVER_PATH["name"]))

    # history_request(1): a (late) subscriber gets the current sample as soon as the publisher
    # next updates its connections (map-fusion does on every heartbeat, rover-nav on its next
    # path).
    belief_sub = belief_service.subscriber_builder().history_request(BELIEF["history_size"]).create()
    path_sub = path_service.subscriber_builder().history_request(ROVER_PATH["history_size"]).create()
    belief_listener = belief_event.listener_builder().create()
    path_listener = path_event.listener_builder().create()

    waitset = iox2.WaitSetBuilder.new().create(iox2.ServiceType.Ipc)
    guards = [waitset.attach_notification(belief_listener), waitset.attach_notification(path_listener)]
    if ready:
        print("ready", file=sys.stderr, flush=True)

    belief = None
    path = None
    last_new = time.monotonic()
    while True:
        # Drain first: history samples arrive without a notification of their own. Each
        # sample is released (delete()) before the next receive(): the services allow one
        # borrowed sample per subscriber, and a Python reference would keep it borrowed.
        got_new = False
        while (sample := belief_sub.receive()) is not None:
            belief = read_belief(sample)  # the newest wins
            sample.delete()
            got_new = True
        while (sample := path_sub.receive()) is not None:
            path = read_path(sample)
            sample.delete()
            got_new = True
        sample = None
        now = time.monotonic()
        if got_new:
            last_new = now
        if belief is not None and path is not None and now - last_new >= settle:
            break
        if now >= deadline:
            missing = [w for w, v in (("belief", belief), ("rover path", path)) if v is None]
            raise ClientError(
                f"timeout after {timeout} s: no {' and no '.join(missing)} received"
                if missing
                else f"timeout after {timeout} s: samples kept arriving"
            )
        # Sleep until a notification, the end of the settle window, or (at most 0.2 s, so a
        # history sample delivered without a notification is noticed) the next check.
        wait = min(deadline - now, 0.2)
        if belief is not None and path is not None:
            wait = min(wait, max(settle - (now - last_new), 0.0))
        result = waitset.wait_and_process_with_timeout(iox2.Duration.from_secs_f64(max(wait, 0.001)))
        if result[1] in (iox2.WaitSetRunResult.TerminationRequest, iox2.WaitSetRunResult.Interrupt):
            raise ClientError("interrupted")
        belief_listener.try_wait()
        path_listener.try_wait()

    for g in guards:
        g.delete()
    return {"domain": domain, **asked, **belief, **path}


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--domain", help="iceoryx2 domain of the running set")
    parser.add_argument("--timeout", type=float, default=20.0, help="longest wait, seconds (default 20)")
    parser.add_argument(
        "--settle",
        type=float,
        default=0.5,
        help="report once nothing new arrived for this long, seconds (default 0.5)",
    )
    parser.add_argument("--ready", action="store_true", help="print 'ready' on stderr once subscribed")
    parser.add_argument("--next-seq", action="store_true", help="first ask map-fusion for the next measurement seq")
    parser.add_argument("--describe", action="store_true", help="print the layouts and QoS as JSON and exit")
    args = parser.parse_args(argv)
    if args.describe:
        print(json.dumps(describe()))
        return 0
    if args.domain is None:
        parser.error("--domain is required")
    if not (args.timeout > 0 and args.settle >= 0):
        parser.error("--timeout must be > 0 and --settle >= 0")
    try:
        out = run(args.domain, args.timeout, args.settle, args.ready, args.next_seq)
    except ClientError as e:
        print(f"belief_client: {e}", file=sys.stderr)
        return 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
