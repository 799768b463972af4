"""
``fly --network hosts``: each UAV, the planner, the simulator on a network host of its own.

Every UAV's controller, the planner, and the simulator with the recorder each run on a
network host of their own (a Linux network namespace), joined by one private bridge.

Layout, for a flight of fly pid P and members u_0 … u_{m-1} (names are per flight, so
flights never meet, and :func:`clean_stale` finds those of a fly that is gone):

    tcn<P>-br           the bridge's namespace: bridge ``br0`` and one veth end per host
    tcn<P>-sim          simulator, recorder and fly's own node      10.213.0.2/24
    tcn<P>-plan         the planner                                 10.213.0.3/24
    tcn<P>-u<i>         member i's controller                       10.213.0.(10 + i)/24

Each host's veth end is ``eth0`` inside its namespace; the other end, ``h<k>``, is a port of
``br0`` in ``tcn<P>-br``. Every link is created directly in its namespaces: nothing is ever
in the machine's own namespace, no namespace has a default route (only the /24 of its
``eth0``; IPv6 is off in every namespace), and the bridge has no address and no port but
the hosts' veths — no packet can reach a real interface.

**Discovery and transport.** Discovery goes through one **discovery server**
(Fast DDS' ``fast-discovery-server``, what ``fastdds discovery`` starts; the ground station's
in the field), which :meth:`NetworkHosts.create` starts on the simulator's host at
``10.213.0.2:DISCOVERY_PORT`` (:func:`discovery_server_xml`). Every process of the flight is
its client (:func:`profile_xml`): the simulator's host holds SUPER_CLIENTs (the simulator,
the recorder and fly's own node read the whole graph), every other host plain CLIENTs, which
learn only what matches their own endpoints. Each participant then exchanges discovery with
the server alone — m + 3 reliable sessions instead of every pair of (m + 4) participants:
with the participants announcing themselves to each other (``ROS_STATIC_PEERS``, as before),
sixteen idle controllers behind 2 Mbit/s links kept the load average at 15–27 and a
16-member plan took 19–29 s from the planner's start to reach them all; through the server
the load stays at 3–11 and the plan takes 4–5.5 s (bench/README.md, ``network.py``). Every
process runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and no ``ROS_STATIC_PEERS``;
nothing is multicast (measured with tcpdump on the bridge). Every process of a host gets a
Fast DDS profile (``DIR/logs/network/<host>.xml``): the UDPv4 transport only
(``useBuiltinTransports`` false: no shared-memory transport), datagrams kept under the
bridge's MTU (``maxMessageSize`` MAX_MESSAGE: a large sample goes as RTPS fragments,
repaired one by one, never as IP fragments of which one lost piece loses the lot), the
flight's own writers heartbeating every FAST_HEARTBEAT_MS and every other writer every
DEFAULT_HEARTBEAT_MS. Each process also gets a private ``/dev/shm`` (a tmpfs in its own
mount namespace), so that no two processes can share memory whatever a transport tries.

**Faults**, on every UAV host's link (inside its namespace; both directions):
``--loss P``: iptables ``-m statistic --mode random --probability P -j DROP`` on INPUT and
OUTPUT of ``eth0`` (a packet between a UAV and the ground crosses one such link, between
two UAVs two); ``--bandwidth RATE``: ``tc qdisc … tbf rate RATE`` on the host's ``eth0``
and on its port of the bridge; ``--blackout MEMBER:START_S:DURATION_S``: a DROP of
everything on that host's ``eth0`` from START_S to START_S + DURATION_S of flight time,
counted from the flight start S on /team/flight_start (:class:`Blackouts`), applied through
an ``iptables-restore`` started in that host beforehand (within 1 ms of its time here).

**Cleanup.** :meth:`NetworkHosts.destroy` kills what is left in the namespaces and deletes
them (their veths, qdiscs and rules go with them; :func:`delete_namespaces`, two commands
in all); fly calls it in ``finally`` and at exit.
A fly killed outright (SIGKILL) leaves its namespaces: the next ``--network hosts`` flight
removes those whose fly pid is gone (:func:`clean_stale`).
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
from dataclasses import dataclass
import json
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import threading
from typing import Any, Callable, Iterable, Iterator

from team_control.contract.names import (CLOCK, cmd_topic, DIAGNOSTICS, FLIGHT_START,
                                         FLIGHT_STATUS, gains_topic, MARKERS, nominal_topic,
                                         pose_topic, STOPPED, TEAM_POSES, TUBE, velocity_topic)
from team_control.errors import BadInput, FlightFailed

PREFIX = 'tcn'
"""Namespace names: ``tcn<fly pid>-<host>``."""

SUBNET = '10.213.0'
"""The flight's /24 (RFC 1918), used only inside the flight's namespaces."""

SIM_HOST, PLAN_HOST = 'sim', 'plan'
MAX_MESSAGE = 1400
"""Largest UDP payload Fast DDS sends (bytes): under the 1500-byte MTU with IP and UDP headers."""

PEER_RANGE = 3
"""Participant ids per host: the most processes a host runs (the simulator's: recorder,
simulator, fly's node). Each gets its own id (:meth:`NetworkHosts.profile`), so its own
ports."""

TBF_LATENCY = '200ms'
"""tc tbf: the longest a packet may wait in the queue (the queue is sized from it)."""

CAP_NET_ADMIN, CAP_SYS_ADMIN = 12, 21
CLONE_NEWNET = 0x40000000

_NAME = re.compile(rf'^{PREFIX}(\d+)-')
_RATE = re.compile(r'^[0-9]+(\.[0-9]+)?([kmgt]?(bit|bps)|[kmgt]?)$', re.IGNORECASE)


@dataclass(frozen=True)
class Blackout:
    """One UAV host cut off from ``start`` s to ``start + duration`` s of flight time."""

    member: str
    start: float
    duration: float

    @classmethod
    def parse(cls, text: str, members: tuple[str, ...]) -> Blackout:
        """Parse MEMBER:START_S:DURATION_S or raise BadInput naming what is wrong."""
        parts = text.split(':')
        if len(parts) != 3:
            raise BadInput(f'--blackout must be MEMBER:START_S:DURATION_S, got {text!r}')
        member, start, duration = parts
        if member not in members:
            raise BadInput(f'--blackout {text}: {member!r} is not a member of the scenario '
                           f'({", ".join(members)})')
        try:
            begin, length = float(start), float(duration)
        except ValueError:
            raise BadInput(f'--blackout {text}: START_S and DURATION_S must be numbers') \
                from None
        if not begin >= 0.0 or not length > 0.0 or not (begin + length) < float('inf'):
            raise BadInput(f'--blackout {text}: START_S must be >= 0 and DURATION_S > 0')
        return cls(member, begin, length)


@dataclass(frozen=True)
class Faults:
    """What ``--loss``, ``--bandwidth`` and ``--blackout`` ask for."""

    loss: float = 0.0
    bandwidth: str = ''
    blackouts: tuple[Blackout, ...] = ()

    def check(self) -> None:
        """Raise BadInput on a loss outside [0, 1) or a rate tc would not take."""
        if not 0.0 <= self.loss < 1.0:
            raise BadInput(f'--loss must be a share in [0, 1), got {self.loss:g}')
        if self.bandwidth and not _RATE.match(self.bandwidth):
            raise BadInput(f'--bandwidth must be a tc rate such as 2mbit or 500kbit, got '
                           f'{self.bandwidth!r}')


@dataclass
class Host:
    """One network host of the flight."""

    role: str
    """``sim``, ``plan`` or ``u<i>``."""
    netns: str
    address: str
    port: str
    """Its veth end on the bridge (in the bridge's namespace)."""
    member: str | None = None

    @property
    def mac(self) -> str:
        """Return its eth0's MAC address: locally administered, 02:00 then its IPv4 address."""
        return '02:00:' + ':'.join(f'{int(part):02x}' for part in self.address.split('.'))


def capable() -> bool:
    """Return whether this process may make namespaces and links (root, or both capabilities)."""
    if os.geteuid() == 0:
        return True
    try:
        for line in Path('/proc/self/status').read_text().splitlines():
            if line.startswith('CapEff:'):
                caps = int(line.split()[1], 16)
                return bool(caps >> CAP_NET_ADMIN & 1 and caps >> CAP_SYS_ADMIN & 1)
    except (OSError, ValueError):
        pass
    return False


def run(*argv: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run one ``ip``/``iptables``/``tc`` command; raise FlightFailed with its error line."""
    result = subprocess.run(argv, capture_output=True, text=True, stdin=subprocess.DEVNULL)
    if check and result.returncode != 0:
        line = (result.stderr.strip() or result.stdout.strip()).splitlines()
        raise FlightFailed(f'network hosts: {" ".join(argv)}: '
                           f'{line[-1] if line else f"status {result.returncode}"}')
    return result


def namespaces() -> list[str]:
    """Return the names of the machine's named network namespaces, as ip netns lists them."""
    result = run('ip', 'netns', 'list', check=False)
    return [line.split()[0] for line in result.stdout.splitlines() if line.strip()]


def pid_alive(pid: int) -> bool:
    """Return whether process ``pid`` exists."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def delete_namespace(name: str) -> None:
    """Kill every process left in namespace ``name``, then delete it (links and rules go too)."""
    delete_namespaces([name])


def delete_namespaces(names: list[str]) -> None:
    """
    Kill every process left in the namespaces ``names``, then delete them all.

    One look at /proc finds the processes (a process is in a namespace when its
    ``/proc/PID/ns/net`` is the inode ``/run/netns/NAME`` binds) and one ``ip -batch`` deletes
    the namespaces: two commands whatever their number, not two per namespace (134 at
    m = 64: seconds on a starved machine).
    """
    inodes = set()
    for name in names:
        with contextlib.suppress(OSError):
            inodes.add(os.stat(f'/run/netns/{name}').st_ino)
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            with contextlib.suppress(OSError):
                if os.stat(entry / 'ns' / 'net').st_ino in inodes:
                    os.kill(int(entry.name), signal.SIGKILL)
    if names:
        subprocess.run(['ip', '-force', '-batch', '-'], input=''.join(
            f'netns del {name}\n' for name in names), capture_output=True, text=True)


def clean_stale() -> list[str]:
    """Delete the namespaces of ``--network hosts`` flights whose fly is gone; return them."""
    stale = [name for name in namespaces()
             if (match := _NAME.match(name)) and not pid_alive(int(match[1]))]
    delete_namespaces(stale)
    return stale


PACE_SHARE = 0.5
"""Share of a UAV host's link rate (``--bandwidth``) the planner's writer of one plan
message to that host may send at (:func:`profile_xml`)."""

PACED_HEARTBEAT_MS = 500
"""A paced writer's heartbeat period [ms]. Each heartbeat makes the reader ask again for
every fragment it lacks, and the ones still queued on the link (up to TBF_LATENCY) are
then sent twice: at the package's 100 ms the planner sent 5.0 MB down one 2 Mbit/s link
for a 0.62 MB plan (m = 16, 3-D, measured on the bridge)."""

PACED_NACK_SUPPRESSION_MS = 300
"""A paced writer ignores a reader's request for a fragment it sent less than this long
ago [ms] (nackSupressionDuration): longer than a fragment waits in the link's queue."""

DEFAULT_HEARTBEAT_MS = 3000
"""Heartbeat period [ms] of every other writer (Fast DDS' own default): the graph's
``ros_discovery_info``, /rosout, /parameter_events. Every participant has a reliable
``ros_discovery_info`` writer matched with every other participant's reader; at the
package's 100 ms, m = 32 in 3-D over 2 Mbit/s links carried ~400 of their heartbeats a
second into each UAV host (and as many acknowledgements out), and the load average rose
to 60–90 with nothing flying."""

FAST_HEARTBEAT_MS = 100
"""Heartbeat period [ms] of the flight's own writers (:meth:`NetworkHosts.fast_topics`):
the package's setting (config/fastdds.xml), so that a lost command, pose or plan fragment
is repaired within 0.1 s."""

PACE_PERIOD_MS = 20
"""A pacing flow controller's period [ms]: it sends at most rate × period bytes in each."""

_UNIT = {'': 1.0, 'k': 1e3, 'm': 1e6, 'g': 1e9, 't': 1e12}


def rate_bytes(rate: str) -> float:
    """
    Return a tc rate (``--bandwidth``: 2mbit, 500kbit, 1mbps) in bytes per second.

    tc's units: ``bit`` (and a bare number) bits per second, ``bps`` bytes per second,
    with the decimal prefixes k, m, g, t (tc(8), RATES).
    """
    match = re.fullmatch(r'([0-9]+(?:\.[0-9]+)?)([kmgt]?)(bit|bps|)', rate.strip().lower())
    if match is None:
        raise BadInput(f'--bandwidth must be a tc rate such as 2mbit or 500kbit, got {rate!r}')
    value = float(match[1]) * _UNIT[match[2]]
    return value if match[3] == 'bps' else value / 8.0


def _duration(ms: int) -> str:
    """Return a Fast DDS XML duration of ``ms`` milliseconds."""
    return f'<sec>{ms // 1000}</sec><nanosec>{ms % 1000 * 1_000_000}</nanosec>'


def _paced_writers(paced: dict[str, float]) -> tuple[str, str]:
    """Return the flow controllers and data-writer profiles of :func:`profile_xml`'s ``paced``."""
    controllers, writers = [], []
    for k, (topic, rate) in enumerate(sorted(paced.items())):
        name = f'team_pace_{k}'
        per_period = max(MAX_MESSAGE, int(rate * PACE_PERIOD_MS / 1000.0))
        controllers.append(f"""
        <flow_controller_descriptor>
          <name>{name}</name>
          <scheduler>FIFO</scheduler>
          <max_bytes_per_period>{per_period}</max_bytes_per_period>
          <period_ms>{PACE_PERIOD_MS}</period_ms>
        </flow_controller_descriptor>""")
        writers.append(_writer(
            'data_writer', f'profile_name="{topic}"',
            f'<kind>ASYNCHRONOUS</kind><flow_controller_name>{name}</flow_controller_name>',
            PACED_HEARTBEAT_MS, PACED_NACK_SUPPRESSION_MS))
    listed = (f"""
      <flow_controller_descriptor_list>{''.join(controllers)}
      </flow_controller_descriptor_list>""" if controllers else '')
    return listed, ''.join(writers)


DISCOVERY = 'server'
"""How the hosts find each other: ``server``, through the flight's discovery server (module
docstring); ``peers``, every participant announcing itself to every host's address
(``ROS_STATIC_PEERS``, PEER_RANGE participant ids per host) — what the flights did before
the server, kept for bench/network.py's baseline."""

DISCOVERY_PORT = 11811
"""UDP port of the flight's discovery server on the simulator's host (Fast DDS' default)."""

DISCOVERY_PREFIX = '44.53.00.5f.45.50.52.4f.53.49.4d.41'
"""The discovery server's GUID prefix: Fast DDS' default for server id 0 ("DS", 0, "_EPROSIMA")."""

DISCOVERY_SERVER = 'fast-discovery-server'
"""Fast DDS' discovery server executable (the fastrtps package; ``fastdds discovery`` runs it)."""


def _transport(extra: str = '') -> str:
    """Return the profiles' one transport, ``team_udp``: UDPv4, MAX_MESSAGE, and ``extra``."""
    return f"""  <transport_descriptors>
    <transport_descriptor>
      <transport_id>team_udp</transport_id>
      <type>UDPv4</type>
      <maxMessageSize>{MAX_MESSAGE}</maxMessageSize>{extra}
    </transport_descriptor>
  </transport_descriptors>"""


def discovery_server_xml(address: str) -> str:
    """
    Return the Fast DDS profile of the flight's discovery server, listening on ``address``.

    A SERVER participant, UDPv4 only, at DISCOVERY_PREFIX and ``address``:DISCOVERY_PORT.
    """
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- team-control fly, network hosts: the discovery server on {address} -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
{_transport()}
  <participant profile_name="team_control_discovery_server" is_default_profile="true">
    <rtps>
      <prefix>{DISCOVERY_PREFIX}</prefix>
      <useBuiltinTransports>false</useBuiltinTransports>
      <userTransports><transport_id>team_udp</transport_id></userTransports>
      <builtin>
        <discovery_config><discoveryProtocol>SERVER</discoveryProtocol></discovery_config>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>{address}</address><port>{DISCOVERY_PORT}</port></udpv4></locator>
        </metatrafficUnicastLocatorList>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""


SYNCHRONOUS = '<kind>SYNCHRONOUS</kind>'
"""The publish mode of every writer but the paced ones: rmw_fastrtps' own default."""


def _writer(element: str, attributes: str, mode: str, heartbeat_ms: int,
            nack_suppression_ms: int | None = None) -> str:
    """
    Return one writer profile of :func:`profile_xml` (``element``: publisher, data_writer).

    rmw_fastrtps' own defaults (no data sharing, preallocated with realloc) but for the
    publish ``mode`` and the heartbeat period [ms] (and the NACK suppression [ms], if given).
    """
    nack = ('' if nack_suppression_ms is None else
            f'\n      <nackSupressionDuration>{_duration(nack_suppression_ms)}'
            '</nackSupressionDuration>')
    return f"""
  <{element} {attributes}>
    <qos>
      <publishMode>{mode}</publishMode>
      <data_sharing><kind>OFF</kind></data_sharing>
    </qos>
    <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    <times>
      <heartbeatPeriod>{_duration(heartbeat_ms)}</heartbeatPeriod>{nack}
    </times>
  </{element}>"""


def profile_xml(address: str, participant_id: int, paced: dict[str, float] | None = None,
                server: str | None = None, super_client: bool = False,
                fast: Iterable[str] = ()) -> str:
    """
    Return the Fast DDS profile of a process on the host at ``address``: UDPv4 only.

    ``participant_id``: its participant's id, unique on its host. Fast DDS picks a free id
    by the port files in /dev/shm, which the processes' private /dev/shm hide from each
    other: two processes of a host would take the same id (and ports) without it.

    ``server``: the discovery server's address; the process is its SUPER_CLIENT with
    ``super_client`` (it reads the whole graph), else its CLIENT. None: simple discovery,
    announced to PEER_RANGE participant ids of every ROS_STATIC_PEERS address.

    ``fast``: the topics whose writers keep the package's heartbeat of FAST_HEARTBEAT_MS
    (config/fastdds.xml); every other writer heartbeats every DEFAULT_HEARTBEAT_MS. It
    keeps the package's twenty initial announcements, 150 ms apart.

    ``paced``: topic → bytes per second. Each of these topics' writers publishes
    asynchronously through a flow controller of its own that sends at most that rate
    (``PACE_PERIOD_MS`` periods): a plan message of hundreds of kB for a host behind a thin
    link then leaves at the link's pace, instead of as one burst that the link's queue
    drops most of and that the writer repairs fragment by fragment, many times over. The
    process must run with ``RMW_FASTRTPS_USE_QOS_FROM_XML=1`` (rmw_fastrtps otherwise
    overrides the publish mode); the default writer and reader profiles then state
    rmw_fastrtps' own defaults (synchronous, preallocated with realloc, no data sharing:
    Fast DDS' own default would try shared memory between the processes of a host, which
    their private /dev/shm refuse, with an error line each), so nothing else changes.
    """
    locator = f'<locator><udpv4><address>{address}</address></udpv4></locator>'
    controllers, writers = _paced_writers(paced or {})
    default_writer = _writer('publisher', 'profile_name="team_control_writer" '
                             'is_default_profile="true"', SYNCHRONOUS, DEFAULT_HEARTBEAT_MS)
    fast_writers = ''.join(_writer('data_writer', f'profile_name="{topic}"', SYNCHRONOUS,
                                   FAST_HEARTBEAT_MS)
                           for topic in fast if topic not in (paced or {}))
    discovery = ''
    peers = ('' if server is not None
             else f'\n      <maxInitialPeersRange>{PEER_RANGE}</maxInitialPeersRange>')
    if server is not None:
        discovery = f"""
          <discoveryProtocol>{'SUPER_CLIENT' if super_client else 'CLIENT'}</discoveryProtocol>
          <discoveryServersList>
            <RemoteServer prefix="{DISCOVERY_PREFIX}">
              <metatrafficUnicastLocatorList>
                <locator><udpv4><address>{server}</address><port>{DISCOVERY_PORT}</port></udpv4></locator>
              </metatrafficUnicastLocatorList>
            </RemoteServer>
          </discoveryServersList>"""
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- team-control fly, network hosts: the profile of the host {address} -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
{_transport(peers)}
  <participant profile_name="team_control_host" is_default_profile="true">
    <rtps>
      <useBuiltinTransports>false</useBuiltinTransports>
      <userTransports><transport_id>team_udp</transport_id></userTransports>
      <participantID>{participant_id}</participantID>
      <defaultUnicastLocatorList>{locator}</defaultUnicastLocatorList>
      <builtin>
        <metatrafficUnicastLocatorList>{locator}</metatrafficUnicastLocatorList>
        <discovery_config>{discovery}
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>150000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>{controllers}
    </rtps>
  </participant>{default_writer}
  <subscriber profile_name="team_control_reader" is_default_profile="true">
    <qos><data_sharing><kind>OFF</kind></data_sharing></qos>
    <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
  </subscriber>{writers}{fast_writers}
</profiles>
"""


SHM_WRAPPER = ('mount -t tmpfs -o size=256m,mode=1777 team_control_shm /dev/shm && '
               'FASTRTPS_DEFAULT_PROFILES_FILE="$0" FASTDDS_DEFAULT_PROFILES_FILE="$0" '
               'RMW_FASTRTPS_USE_QOS_FROM_XML=1 exec "$@"')
"""In the new process' own mount namespace (``ip netns exec`` makes one): a private
/dev/shm, the host's profile, then the executable (same pid: ``ip netns exec`` and ``sh``
exec, they do not fork)."""


class NetworkHosts:
    """The namespaces, bridge, links and faults of one flight (module docstring)."""

    def __init__(self, members: tuple[str, ...], faults: Faults, directory: Path,
                 pid: int | None = None) -> None:
        """Describe the hosts; nothing is created yet."""
        self.pid = os.getpid() if pid is None else pid
        self.faults = faults
        self.directory = directory
        base = f'{PREFIX}{self.pid}'
        self.bridge_ns = f'{base}-br'
        roles = [(SIM_HOST, None, 2), (PLAN_HOST, None, 3),
                 *[(f'u{i}', name, 10 + i) for i, name in enumerate(members)]]
        if len(roles) + 10 > 254:
            raise BadInput(f'--network hosts: at most {254 - 12} members on one /24, '
                           f'got {len(members)}')
        self.hosts = [Host(role, f'{base}-{role}', f'{SUBNET}.{octet}', f'h{k}', member)
                      for k, (role, member, octet) in enumerate(roles)]
        self.by_member = {h.member: h for h in self.hosts if h.member is not None}
        self.created: list[str] = []
        self.participants: dict[str, int] = {}
        """Participant ids given out per host (:meth:`profile`)."""
        self.restorers: dict[str, subprocess.Popen[str]] = {}
        """Blackouts: one ``iptables-restore`` per member cut off (:meth:`cut`)."""
        self.events: list[dict[str, Any]] = []
        """What was applied when (blackouts), for DIR/logs/network.json."""
        self.lock = threading.Lock()
        self.blackouts: Blackouts | None = None
        self.discovery = DISCOVERY
        """``server`` or ``peers`` (DISCOVERY)."""
        self.server: subprocess.Popen[bytes] | None = None
        """The flight's discovery server (:meth:`start_discovery_server`)."""
        atexit.register(self.destroy)

    def host(self, role: str) -> Host:
        """Return the host of ``role`` (``sim``, ``plan``) or of member ``role``."""
        if role in self.by_member:
            return self.by_member[role]
        return next(h for h in self.hosts if h.role == role)

    @property
    def subnet(self) -> str:
        """Return the flight's network, CIDR."""
        return f'{SUBNET}.0/24'

    def profile(self, host: Host) -> Path:
        """Write the Fast DDS profile of the next process of ``host``; return its path."""
        with self.lock:
            index = self.participants.get(host.role, 0)
            self.participants[host.role] = index + 1
        if index >= PEER_RANGE:
            raise FlightFailed(f'network hosts: more than {PEER_RANGE} processes on {host.role}')
        self.directory.mkdir(parents=True, exist_ok=True)
        path = self.directory / f'{host.role}-{index}.xml'
        path.write_text(profile_xml(host.address, index, self.paced() if host.role == PLAN_HOST
                                    else None, server=(self.host(SIM_HOST).address
                                                       if self.discovery == 'server' else None),
                                    super_client=host.role == SIM_HOST,
                                    fast=self.fast_topics(host)))
        return path

    @property
    def server_at(self) -> str | None:
        """Return the discovery server's ``address:port`` (None: ``peers`` discovery)."""
        if self.discovery != 'server':
            return None
        return f'{self.host(SIM_HOST).address}:{DISCOVERY_PORT}'

    def discovery_said(self) -> str:
        """Return where discovery goes, said for fly's log line (', discovery server at …')."""
        at = self.server_at
        return ', discovery to every host' if at is None else f', discovery server at {at}'

    def fast_topics(self, host: Host) -> list[str]:
        """
        Return the flight's own topics ``host`` may write, which heartbeat every FAST_HEARTBEAT_MS.

        The team's topics, and the per-member ones of every member on the simulator's and
        the planner's hosts (they write every member's poses, velocities and gains), of its
        own member only on a UAV's host (its controller writes its own commands): a UAV's
        profile does not grow with the team.
        """
        members = self.by_member if host.member is None else [host.member]
        own = [f(member) for member in members
               for f in (cmd_topic, pose_topic, velocity_topic, nominal_topic, gains_topic)]
        return [TUBE, TEAM_POSES, MARKERS, CLOCK, DIAGNOSTICS, FLIGHT_START, FLIGHT_STATUS,
                STOPPED, *own]

    def start_discovery_server(self) -> None:
        """
        Start the flight's discovery server on the simulator's host (module docstring).

        Its output goes to ``discovery_server.log`` next to the profiles' directory
        (DIR/logs/); it dies with the host's namespace (:meth:`destroy`).
        """
        host = self.host(SIM_HOST)
        log = self.directory.parent / 'discovery_server.log'
        profile = self.directory / 'discovery-server.xml'
        profile.write_text(discovery_server_xml(host.address))
        exe = shutil.which(DISCOVERY_SERVER, path=os.pathsep.join(
            [str(Path(sys.prefix) / 'bin'), os.environ.get('PATH', '')]))
        if exe is None:
            raise FlightFailed(f'network hosts: {DISCOVERY_SERVER} not found (Fast DDS tools)')
        with open(log, 'wb') as out:
            self.server = subprocess.Popen(
                ['ip', 'netns', 'exec', host.netns, 'sh', '-c', SHM_WRAPPER, str(profile),
                 exe, '-x', str(profile)], stdout=out, stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL)

    def paced(self) -> dict[str, float]:
        """
        Return the planner's plan topics → the rate [bytes/s] their writers send at.

        With ``--bandwidth``: each member's gains, and the tube, at PACE_SHARE of a host's
        link. The tube's writer sends each fragment to all its readers at once, and its flow
        controller counts it once: each host's link sees the tube at that rate too
        (measured: paced at the link's rate times the number of hosts, its bursts overran
        the links' queues and it went 2.3 times over).
        """
        if not self.faults.bandwidth:
            return {}
        rate = PACE_SHARE * rate_bytes(self.faults.bandwidth)
        return {TUBE: rate,
                **{gains_topic(member): rate for member in self.by_member}}

    # creation ----------------------------------------------------------------------------

    def create(self, check: Callable[[], None] = lambda: None) -> None:
        """
        Make the namespaces, the bridge, the links, the profiles and the faults.

        ``check`` is called before each host: what it raises (fly's Interrupted on a
        signal) stops the creation, and what was made is deleted before it propagates.
        """
        clean_stale()
        self.directory.mkdir(parents=True, exist_ok=True)
        try:
            self._netns_add(self.bridge_ns)
            br = ('ip', '-n', self.bridge_ns)
            run(*br, 'link', 'set', 'lo', 'up')
            # no multicast of its own (no IGMP reports from the bridge's own interface)
            run(*br, 'link', 'add', 'br0', 'type', 'bridge', 'mcast_snooping', '0')
            run(*br, 'link', 'set', 'br0', 'multicast', 'off', 'up')
            for host in self.hosts:
                check()
                self._netns_add(host.netns)
                run('ip', 'link', 'add', 'eth0', 'netns', host.netns, 'address', host.mac,
                    'type', 'veth', 'peer', 'name', host.port, 'netns', self.bridge_ns)
                run(*br, 'link', 'set', host.port, 'master', 'br0', 'up')
                inside = ('ip', '-n', host.netns)
                run(*inside, 'link', 'set', 'lo', 'up')
                run(*inside, 'addr', 'add', f'{host.address}/24', 'dev', 'eth0')
                run(*inside, 'link', 'set', 'eth0', 'up')
                if host.member is not None:
                    self._faults(host)
            for host in self.hosts:
                check()
                self._neighbours(host)
            if self.discovery == 'server':
                self.start_discovery_server()
        except BaseException:
            self.destroy()
            raise

    def _netns_add(self, name: str) -> None:
        """Make namespace ``name``, IPv6 off in it (IPv4 unicast is all the flight sends)."""
        run('ip', 'netns', 'add', name)
        self.created.append(name)
        run('ip', 'netns', 'exec', name, 'sysctl', '-q', '-w',
            'net.ipv6.conf.all.disable_ipv6=1', 'net.ipv6.conf.default.disable_ipv6=1')

    def _neighbours(self, host: Host) -> None:
        """
        Give ``host`` every other host's MAC address as a permanent neighbour (no ARP).

        The kernel's neighbour table is shared by every namespace, and holds at most
        ``net.ipv4.neigh.default.gc_thresh3`` (1 024 by default) entries learnt by ARP:
        hosts that all talk to all fill it from m ≈ 30 on (m + 3 hosts, (m + 3)² entries),
        and a host that starts talking last (the planner) then cannot resolve anyone — its
        every datagram is dropped unsent ("neighbor table overflow" in the kernel's log;
        m = 64 never got its plan). Permanent entries are not counted against that limit;
        they go with the namespace. One ``ip -batch`` per host.
        """
        lines = ''.join(f'neigh replace {other.address} lladdr {other.mac} dev eth0 '
                        'nud permanent\n' for other in self.hosts if other is not host)
        done = subprocess.run(['ip', '-n', host.netns, '-batch', '-'], input=lines,
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise FlightFailed(f'network hosts: neighbours of {host.netns}: '
                               f'{done.stderr.strip() or done.returncode}')

    def _faults(self, host: Host) -> None:
        """Loss and bandwidth on a UAV host's link (module docstring)."""
        faults = self.faults
        if faults.loss > 0.0:
            for chain, way in (('INPUT', '-i'), ('OUTPUT', '-o')):
                self.iptables(host, '-A', chain, way, 'eth0', '-m', 'statistic', '--mode',
                              'random', '--probability', f'{faults.loss:.6g}', '-j', 'DROP')
        if faults.bandwidth:
            for ns, dev in ((host.netns, 'eth0'), (self.bridge_ns, host.port)):
                run('ip', 'netns', 'exec', ns, 'tc', 'qdisc', 'add', 'dev', dev, 'root', 'tbf',
                    'rate', faults.bandwidth, 'burst', '32kbit', 'latency', TBF_LATENCY)

    def iptables(self, host: Host, *rule: str) -> None:
        """Apply one iptables command inside ``host``'s namespace."""
        run('ip', 'netns', 'exec', host.netns, 'iptables', '-w', *rule)

    # processes ---------------------------------------------------------------------------

    def wrap(self, host: Host, argv: list[str]) -> list[str]:
        """Return ``argv`` run on ``host``: its namespace, a private /dev/shm, its profile."""
        return ['ip', 'netns', 'exec', host.netns, 'sh', '-c', SHM_WRAPPER,
                str(self.profile(host)), *argv]

    def environment(self, env: dict[str, str]) -> dict[str, str]:
        """Return ``env`` for the hosts: LOCALHOST, static peers only for ``peers`` discovery."""
        env = dict(env)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env.pop('ROS_STATIC_PEERS', None)
        if self.discovery == 'peers':
            env['ROS_STATIC_PEERS'] = ';'.join(h.address for h in self.hosts)
        env.pop('ROS_LOCALHOST_ONLY', None)
        return env

    @contextlib.contextmanager
    def entered(self, role: str) -> Iterator[None]:
        """
        Run the calling thread in ``role``'s namespace meanwhile (setns(2)), then come back.

        fly's own node is started in it: the threads its middleware starts then live there
        too (a thread's network namespace is inherited by the threads it creates).
        """
        libc = ctypes.CDLL(None, use_errno=True)
        own = os.open('/proc/thread-self/ns/net', os.O_RDONLY)
        target = os.open(f'/run/netns/{self.host(role).netns}', os.O_RDONLY)
        try:
            if libc.setns(target, CLONE_NEWNET) != 0:
                raise FlightFailed(f'network hosts: setns into {self.host(role).netns}: '
                                   f'{os.strerror(ctypes.get_errno())}')
            try:
                yield
            finally:
                libc.setns(own, CLONE_NEWNET)
        finally:
            os.close(target)
            os.close(own)

    # blackouts and cleanup ---------------------------------------------------------------

    def cut(self, member: str, off: bool) -> None:
        """
        Cut member's host off (``off``) or join it again: DROP everything on its eth0.

        Through the member's ``iptables-restore`` (:meth:`restorer`), which applies a
        block at its COMMIT: a few ms, not the 50–300 ms of starting ``iptables`` on a busy
        machine.
        """
        action = '-I INPUT 1' if off else '-D INPUT'
        out = '-I OUTPUT 1' if off else '-D OUTPUT'
        block = f'*filter\n{action} -i eth0 -j DROP\n{out} -o eth0 -j DROP\nCOMMIT\n'
        stdin = self.restorer(member).stdin
        assert stdin is not None  # started with stdin=PIPE
        with self.lock:
            stdin.write(block)
            stdin.flush()

    def restorer(self, member: str) -> subprocess.Popen[str]:
        """Return the ``iptables-restore --noflush`` waiting on its stdin in member's host."""
        with self.lock:
            if member not in self.restorers:
                self.restorers[member] = subprocess.Popen(
                    ['ip', 'netns', 'exec', self.by_member[member].netns, 'iptables-restore',
                     '-w', '--noflush'], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL, text=True)
            return self.restorers[member]

    def follow(self, flight_start: Callable[[], tuple[str, int] | None],
               now_ns: Callable[[], int]) -> None:
        """Start the blackouts' thread, timed from the flight start (:class:`Blackouts`)."""
        if self.faults.blackouts:
            for member in {b.member for b in self.faults.blackouts}:
                self.restorer(member)         # started now, ready at its time
            self.blackouts = Blackouts(self, flight_start, now_ns)
            self.blackouts.start()

    def record(self, path: Path) -> None:
        """Write what the network was and what was applied when (DIR/logs/network.json)."""
        faults = self.faults
        data = {'hosts': {h.member or h.role: {'namespace': h.netns, 'address': h.address}
                          for h in self.hosts},
                'bridge': self.bridge_ns, 'subnet': self.subnet,
                'discovery': 'peers' if self.server_at is None else f'server {self.server_at}',
                'loss': faults.loss,
                'bandwidth': faults.bandwidth,
                'blackouts': [vars(b) for b in faults.blackouts], 'events': self.events}
        path.write_text(json.dumps(data, indent=2) + '\n')

    def destroy(self) -> None:
        """Stop the blackouts and delete every namespace of the flight (idempotent)."""
        if self.blackouts is not None:
            self.blackouts.stop.set()
        with self.lock:
            created, self.created = self.created, []
            restorers, self.restorers = list(self.restorers.values()), {}
        for restorer in restorers:
            with contextlib.suppress(OSError, ValueError):
                if restorer.stdin is not None:  # started with stdin=PIPE: always
                    restorer.stdin.close()
            with contextlib.suppress(subprocess.TimeoutExpired):
                restorer.wait(2.0)
        delete_namespaces(list(reversed(created)))
        left = [n for n in namespaces() if n in created]
        if left:
            raise FlightFailed(f'network hosts: could not delete {", ".join(left)}')


class Blackouts(threading.Thread):
    """Applies each ``--blackout`` window at S + START_S and lifts it DURATION_S later."""

    def __init__(self, hosts: NetworkHosts, flight_start: Callable[[], tuple[str, int] | None],
                 now_ns: Callable[[], int]) -> None:
        """Make the thread (a daemon: it must never keep fly alive)."""
        super().__init__(name='blackouts', daemon=True)
        self.hosts = hosts
        self.flight_start = flight_start
        self.now_ns = now_ns
        self.stop = threading.Event()

    def run(self) -> None:
        """Wait for S, then cut and join the hosts at their times (ROS clock of fly's node)."""
        while (started := self.flight_start()) is None:
            if self.stop.wait(0.01):
                return
        start_ns = started[1]
        plan = sorted([(b.start, True, b) for b in self.hosts.faults.blackouts]
                      + [(b.start + b.duration, False, b) for b in self.hosts.faults.blackouts],
                      key=lambda e: (e[0], e[1]))
        for at, off, blackout in plan:
            while True:
                left = (start_ns + at * 1e9 - self.now_ns()) / 1e9
                if left <= 0.0:
                    break
                if self.stop.wait(min(left, 0.05)):
                    return
            try:
                self.hosts.cut(blackout.member, off)
            except (OSError, ValueError) as error:     # the flight is being torn down
                print(f'fly: network: could not {"cut" if off else "join"} '
                      f'{blackout.member}: {error}', flush=True)
                return
            applied = (self.now_ns() - start_ns) / 1e9
            self.hosts.events.append({'member': blackout.member,
                                      'what': 'cut off' if off else 'joined',
                                      'scheduled_s': at, 'applied_s': round(applied, 4)})
            print(f'fly: network: {blackout.member} {"cut off" if off else "joined again"} '
                  f'at {applied:.3f} s of flight time', flush=True)
