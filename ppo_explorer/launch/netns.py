"""Linux network namespaces as separate hosts on one machine, for DDS tests across hosts.

A :class:`Topology` is a switch namespace holding a bridge and one namespace per host,
each linked to the bridge by a veth pair (``eth0`` inside the host, ``<tag><host>b``
on the bridge), on a private /24 subnet. Each host gets its loopback up, an address,
and a multicast route (``224.0.0.0/4 dev eth0``) so that Fast DDS's SPDP multicast
discovery leaves the host. The bridge has multicast snooping off: without an IGMP
querier on the segment, snooping would stop forwarding the discovery group once
memberships time out. Nothing is added to the machine's own (root) namespace.

Fast DDS uses shared memory between processes of one machine by default, and shared
memory ignores network namespaces; :func:`write_udp_only_profile` writes a profile
that keeps only UDPv4, so every sample really crosses the veths (and a link cut with
:func:`set_link` really cuts a robot off).

The helpers shell out to ``ip`` (iproute2) and need root (CAP_NET_ADMIN, CAP_SYS_ADMIN);
:func:`unavailable_reason` says why namespaces cannot be made here, or None.

Example (as root)::

    topo = plan(["h0", "r1", "r2"])
    try:
        create(topo)
        subprocess.run(in_host(topo, "r1", ["ping", "-c1", topo.address("h0")]))
    finally:
        destroy(topo)
"""

from __future__ import annotations

import ipaddress
import json
import os
import secrets
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

#: Third octet candidates of the 10.213.X.0/24 subnets (first one free on this machine).
SUBNET_BASE = "10.213"
#: Linux interface names are at most 15 characters.
_IFNAMSIZ = 15
#: The device of every host inside its namespace.
HOST_DEVICE = "eth0"
IP_TIMEOUT_S = 10.0

UDP_ONLY_PROFILE = """\
<?xml version="1.0" encoding="UTF-8" ?>
<!-- UDPv4 only: no shared memory transport, so samples between processes on one
     machine but in different network namespaces go over the (veth) network. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udpv4_only</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="udpv4_only_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>udpv4_only</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""


class NetnsError(RuntimeError):
    """An ``ip`` command failed; the message has the command and its stderr."""


@dataclass(frozen=True)
class Topology:
    """Hosts on one bridge. ``tag`` prefixes every namespace and interface name.

    Attributes
    ----------
    tag : str
        Short unique prefix (letters and digits) of the names of this topology.
    hosts : tuple of str
        Host names (letters and digits, short): namespace ``<tag>-<host>``.
    subnet : str
        The hosts' IPv4 /24 (``10.213.X.0/24``); host ``i`` gets ``.i+1``.
    """

    tag: str
    hosts: tuple
    subnet: str
    _addresses: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def switch(self) -> str:
        """Namespace holding the bridge."""
        return f"{self.tag}-sw"

    @property
    def bridge(self) -> str:
        return f"{self.tag}br"

    def namespace(self, host: str) -> str:
        return f"{self.tag}-{host}"

    def bridge_port(self, host: str) -> str:
        """The veth end on the bridge (in the switch namespace): what a link cut downs."""
        return f"{self.tag}{host}b"

    def _host_end(self, host: str) -> str:  # before it moves into the host and becomes eth0
        return f"{self.tag}{host}a"

    def address(self, host: str) -> str:
        net = ipaddress.ip_network(self.subnet)
        return str(net.network_address + 1 + self.hosts.index(host))

    def to_json(self) -> str:
        return json.dumps({"tag": self.tag, "hosts": list(self.hosts), "subnet": self.subnet})

    @classmethod
    def from_json(cls, text: str) -> Topology:
        data = json.loads(text)
        return cls(tag=data["tag"], hosts=tuple(data["hosts"]), subnet=data["subnet"])


def _host_routes() -> list:
    out = subprocess.run(["ip", "-4", "-o", "route", "show", "table", "all"], capture_output=True,
                         text=True, timeout=IP_TIMEOUT_S).stdout
    nets = []
    for line in out.splitlines():
        word = line.split()[0] if line.split() else ""
        if word in ("default", "local", "broadcast", "multicast", "unreachable", "prohibit"):
            word = line.split()[1] if word != "default" else ""
        try:
            net = ipaddress.ip_network(word, strict=False)
        except ValueError:
            continue
        if net.prefixlen > 0:
            nets.append(net)
    return nets


def free_subnet(used=None) -> str:
    """A 10.213.X.0/24 that overlaps no route of this machine (``used``: networks to avoid)."""
    # Topologies are separate bridges, so two of them may share a subnet; only a route
    # of the machine's own namespace would make addresses ambiguous to a reader.
    used = _host_routes() if used is None else [ipaddress.ip_network(n) for n in used]
    for third in range(1, 255):
        net = ipaddress.ip_network(f"{SUBNET_BASE}.{third}.0/24")
        if not any(net.overlaps(other) for other in used):
            return str(net)
    raise NetnsError(f"no free {SUBNET_BASE}.X.0/24 subnet: all overlap the routes {used}")


def plan(hosts, *, tag: str | None = None, subnet: str | None = None) -> Topology:
    """A topology for ``hosts`` with a fresh unique ``tag`` (nothing is created yet).

    Raises ValueError for a host name that is not short alphanumerics or is repeated.
    """
    hosts = tuple(hosts)
    tag = tag or "sr" + secrets.token_hex(2)
    if len(set(hosts)) != len(hosts):
        raise ValueError(f"hosts: {list(hosts)} has duplicates")
    if len(hosts) > 250:
        raise ValueError(f"hosts: {len(hosts)} hosts do not fit a /24")
    for host in hosts:
        if not host.isalnum() or len(tag) + len(host) + 1 > _IFNAMSIZ or host == "sw":
            raise ValueError(f"host name {host!r}: letters and digits, at most "
                             f"{_IFNAMSIZ - len(tag) - 1} characters, not 'sw'")
    return Topology(tag=tag, hosts=hosts, subnet=subnet or free_subnet())


def _ip(*argv: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run(["ip", *argv], capture_output=True, text=True, timeout=IP_TIMEOUT_S)
    if check and result.returncode != 0:
        raise NetnsError(f"ip {' '.join(argv)}: {result.stderr.strip() or f'exit {result.returncode}'}")
    return result


def _bridge(*argv: str) -> None:
    result = subprocess.run(["bridge", *argv], capture_output=True, text=True, timeout=IP_TIMEOUT_S)
    if result.returncode != 0:
        raise NetnsError(f"bridge {' '.join(argv)}: {result.stderr.strip() or f'exit {result.returncode}'}")


def list_namespaces() -> list[str]:
    if shutil.which("ip") is None:
        return []
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True,
                         timeout=IP_TIMEOUT_S).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def unavailable_reason() -> str | None:
    """Why network namespaces cannot be created here (None when they can).

    Checks for root, the ``ip`` command, and actually creates and deletes a namespace
    and a veth pair (a container without CAP_NET_ADMIN / CAP_SYS_ADMIN fails there).
    """
    if os.geteuid() != 0:
        return f"network namespaces need root (euid is {os.geteuid()})"
    if shutil.which("ip") is None:
        return "the 'ip' command (iproute2) is not installed"
    probe = f"srprobe{secrets.token_hex(2)}"
    try:
        _ip("netns", "add", probe)
        _ip("-n", probe, "link", "add", f"{probe}a", "type", "veth", "peer", "name", f"{probe}b")
        _ip("-n", probe, "link", "add", f"{probe}br", "type", "bridge")
    except (NetnsError, OSError, subprocess.TimeoutExpired) as error:
        return f"cannot create a network namespace with a veth pair and a bridge: {error}"
    finally:
        _ip("netns", "del", probe, check=False)
    return None


def create(topo: Topology, *, multicast: bool = True) -> None:
    """Create the switch, the bridge and every host of ``topo`` (see the module docstring).

    ``multicast=False`` models a network that does not carry multicast (many Wi-Fi
    and cloud networks): the bridge ports do not flood multicast frames
    (``mcast_flood off``; broadcast, hence ARP, still passes), so SPDP multicast
    discovery cannot work and a discovery server is needed. On failure, whatever was
    created is removed again and NetnsError is raised.
    """
    try:
        _ip("netns", "add", topo.switch)
        _ip("-n", topo.switch, "link", "set", "lo", "up")
        _ip("-n", topo.switch, "link", "add", topo.bridge, "type", "bridge", "mcast_snooping", "0")
        _ip("-n", topo.switch, "link", "set", topo.bridge, "up")
        prefix = ipaddress.ip_network(topo.subnet).prefixlen
        for host in topo.hosts:
            ns, end, port = topo.namespace(host), topo._host_end(host), topo.bridge_port(host)
            _ip("netns", "add", ns)
            _ip("-n", ns, "link", "set", "lo", "up")
            # Created inside the switch, the host end then moves into the host namespace.
            _ip("-n", topo.switch, "link", "add", port, "type", "veth", "peer", "name", end)
            _ip("-n", topo.switch, "link", "set", end, "netns", ns)
            _ip("-n", topo.switch, "link", "set", port, "master", topo.bridge)
            _ip("-n", topo.switch, "link", "set", port, "up")
            if not multicast:
                _bridge("-n", topo.switch, "link", "set", "dev", port, "mcast_flood", "off")
            _ip("-n", ns, "link", "set", end, "name", HOST_DEVICE)
            _ip("-n", ns, "addr", "add", f"{topo.address(host)}/{prefix}", "dev", HOST_DEVICE)
            _ip("-n", ns, "link", "set", HOST_DEVICE, "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", HOST_DEVICE)
    except BaseException:
        destroy(topo)
        raise


def destroy(topo: Topology) -> list[str]:
    """Delete every namespace of ``topo`` (their veths and the bridge go with them).

    Idempotent; returns the namespaces of ``topo`` still listed afterwards (empty when
    all went). Processes still running inside a namespace keep it alive, unnamed,
    until they exit.
    """
    for ns in [topo.namespace(h) for h in topo.hosts] + [topo.switch]:
        _ip("netns", "del", ns, check=False)
    return [ns for ns in list_namespaces() if ns.startswith(topo.tag + "-")]


def in_host(topo: Topology, host: str, argv: list[str]) -> list[str]:
    """``argv`` run inside ``host``'s namespace (``ip netns exec`` execs it: same PID)."""
    return ["ip", "netns", "exec", topo.namespace(host), *argv]


def set_link(topo: Topology, host: str, up: bool) -> None:
    """Cut (``up=False``) or restore ``host``'s link: its bridge port goes down / up."""
    _ip("-n", topo.switch, "link", "set", topo.bridge_port(host), "up" if up else "down")


def link_counters(topo: Topology, host: str) -> dict:
    """``rx_packets``, ``tx_packets``, ``rx_bytes``, ``tx_bytes`` of ``host``'s bridge port.

    Seen from the bridge: ``rx`` is what the host sent, ``tx`` what it was sent.
    """
    port = topo.bridge_port(host)
    base = Path("/sys/class/net")
    # /sys shows the namespace of the reader; read the counters inside the switch.
    result = subprocess.run(["ip", "netns", "exec", topo.switch, "cat",
                             *(str(base / port / "statistics" / k) for k in
                               ("rx_packets", "tx_packets", "rx_bytes", "tx_bytes"))],
                            capture_output=True, text=True, timeout=IP_TIMEOUT_S)
    if result.returncode != 0:
        raise NetnsError(f"counters of {port}: {result.stderr.strip()}")
    values = [int(v) for v in result.stdout.split()]
    return dict(zip(("rx_packets", "tx_packets", "rx_bytes", "tx_bytes"), values))


_PROBE_RECEIVER = """
import socket, struct, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("", int(sys.argv[2])))
s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
             struct.pack("4s4s", socket.inet_aton(sys.argv[1]), socket.inet_aton("0.0.0.0")))
s.settimeout(float(sys.argv[3]))
print("ready", flush=True)
try:
    print("got", s.recv(64).decode(), flush=True)
except socket.timeout:
    print("nothing", flush=True)
"""
_PROBE_SENDER = """
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
for _ in range(10):
    s.sendto(b"probe", (sys.argv[1], int(sys.argv[2])))
    time.sleep(0.05)
"""


def multicast_reaches(topo: Topology, sender: str, receiver: str, *, group: str = "239.255.0.1",
                      port: int = 7399, timeout_s: float = 1.5) -> bool:
    """Whether a UDP datagram to multicast ``group`` sent on ``sender`` reaches ``receiver``.

    ``group`` is Fast DDS's SPDP group; port 7399 is below every RTPS port, so a
    running participant does not read the probe.
    """
    python = sys.executable
    rx = subprocess.Popen(in_host(topo, receiver, [python, "-c", _PROBE_RECEIVER, group, str(port),
                                                   str(timeout_s)]),
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        if rx.stdout.readline().strip() != "ready":
            raise NetnsError(f"multicast probe receiver on {receiver}: {rx.stderr.read().strip()}")
        subprocess.run(in_host(topo, sender, [python, "-c", _PROBE_SENDER, group, str(port)]),
                       check=True, capture_output=True, timeout=IP_TIMEOUT_S)
        out, _ = rx.communicate(timeout=timeout_s + IP_TIMEOUT_S)
    finally:
        if rx.poll() is None:
            rx.kill()
            rx.wait()
    return out.startswith("got")


def write_udp_only_profile(path) -> Path:
    """Write the UDPv4-only Fast DDS profile to ``path``; point FASTDDS_DEFAULT_PROFILES_FILE at it."""
    path = Path(path)
    path.write_text(UDP_ONLY_PROFILE)
    return path


def dds_env(profile_path, domain_id: int, base: dict | None = None,
            discovery_server: str | None = None) -> dict:
    """Environment of a node on these hosts: its domain, subnet discovery, UDP only.

    ``discovery_server`` (``"ADDRESS:PORT"``): discovery through that Fast DDS
    discovery server (``ROS_DISCOVERY_SERVER``) instead of multicast.
    """
    env = dict(os.environ if base is None else base)
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_STATIC_PEERS", None)
    env.pop("ROS_DISCOVERY_SERVER", None)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
               FASTDDS_DEFAULT_PROFILES_FILE=str(profile_path),
               FASTRTPS_DEFAULT_PROFILES_FILE=str(profile_path),
               RMW_IMPLEMENTATION="rmw_fastrtps_cpp", PYTHONUNBUFFERED="1")
    if discovery_server:
        env["ROS_DISCOVERY_SERVER"] = discovery_server
    return env
