"""The mission keyring: one Ed25519 key per team node, and the team's messages sealed with it.

Fast DDS as the pip wheels build it has no DDS-Security, and many fleets run without
SROS2, so anyone on the ROS domain can publish on the team's topics. The team therefore
signs its own messages: each node (the world, the coordinator, every agent, the
launcher's monitor) holds its private key, and every node holds the public keys of all
(``keyring.json``). A message is believed only when

- it is sealed (unsigned text is refused while a keyring is in use),
- its signer is a member of the keyring whose role may publish on that topic,
- the signature over the mission id, the topic, the signer, the counter and the body
  verifies, and
- its counter is later than every earlier one of that signer on that topic that this
  receiver accepted (a replay, or a copy sent again, is refused).

Ed25519 rather than HMAC: with a shared or per-node secret every verifier could also
forge; with signatures a robot's key lets it speak only for itself. A sealed message is
its body after one header line::

    SAS1 <signer> <counter> <signature, 86 characters of unpadded base64url>\\n<body>

The counter is the signer's wall clock in nanoseconds when its signer was made, then one
more for each message, so a restarted node goes on past its earlier counters (its clock
must not step back over a restart). The mission id (16 random bytes, in ``keyring.json``)
is signed too: a message of another mission's keyring does not verify in this one.

On disk (:func:`create_keyring`): a folder of owner-only permissions holding
``keyring.json`` (mission id, and each member's role and public key) and
``<name>.key`` per member (its raw 32-byte private key, base64, mode 0600). A real fleet
copies the folder to each robot without the other members' ``.key`` files.
"""

from __future__ import annotations

import base64
import binascii
import json
import os
import re
import secrets
import stat
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

#: The first word of a sealed message (its format's version).
SEAL = "SAS1"
#: The roles of team nodes (the publishers of the topic table, spectral_allocator/ros/topics.py).
ROLES = ("world", "coordinator", "agent", "launcher")
KEYRING_FILE = "keyring.json"
KEYRING_VERSION = 1
#: A member's name: a ROS name part (a robot id, ``coordinator``, ``world``).
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,63}$")
#: The longest header line a receiver reads before it refuses the message unparsed.
MAX_HEADER_CHARS = 200
_SIGNATURE_CHARS = 86


class Refused(ValueError):
    """A message the keyring does not believe; ``reason`` is a short category for counting
    (``unsigned``, ``unknown signer``, ``not allowed``, ``bad signature``, ``replay``)."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class Member:
    name: str
    role: str
    public_key: Ed25519PublicKey


def _b64(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).rstrip(b"=").decode("ascii")


def _unb64(text: str) -> bytes:
    return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))


def _check_name(name) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(f"member name {name!r:.80} must be letters, digits and '_' "
                         "(not starting with a digit), at most 64")
    return name


def members(robots: list[str], *, coordinators: list[str], world: bool, launcher: bool) -> dict[str, str]:
    """Name -> role of a mission's team; a name given twice is refused by name."""
    team = [(name, "coordinator") for name in coordinators] + [(name, "agent") for name in robots]
    team += [("world", "world")] if world else []
    team += [("launcher", "launcher")] if launcher else []
    out: dict[str, str] = {}
    for name, role in team:
        if name in out:
            raise ValueError(f"{name!r} is named twice (as {out[name]} and {role})")
        out[name] = role
    return out


def create_keyring(folder, members: dict[str, str], *, mission: str | None = None) -> Path:
    """A new keyring in ``folder`` (made, owner-only): ``members`` maps each name to its
    role. Refuses a folder that already holds a keyring (a new mission gets new keys)."""
    folder = Path(folder)
    if (folder / KEYRING_FILE).exists():
        raise ValueError(f"{folder}: already holds a keyring; remove it or choose another folder")
    if not members:
        raise ValueError("a keyring needs at least one member")
    for name, role in members.items():
        _check_name(name)
        if role not in ROLES:
            raise ValueError(f"member {name!r}: role {role!r} is not one of {ROLES}")
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    public = {}
    for name, role in members.items():
        key = Ed25519PrivateKey.generate()
        raw = key.private_bytes_raw()
        path = folder / f"{name}.key"
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(descriptor, "w") as file:
            file.write(base64.b64encode(raw).decode("ascii") + "\n")
        public[name] = {"role": role, "public_key": _b64(key.public_key().public_bytes(
            Encoding.Raw, PublicFormat.Raw))}
    document = {"version": KEYRING_VERSION, "mission": mission or secrets.token_hex(16),
                "members": public}
    (folder / KEYRING_FILE).write_text(json.dumps(document, indent=2) + "\n")
    return folder


def _read_members(document: dict, path: Path) -> dict[str, Member]:
    members = document.get("members")
    if not isinstance(members, dict) or not members:
        raise ValueError(f"{path}: 'members' must be an object of at least one member")
    out = {}
    for name, entry in members.items():
        _check_name(name)
        if not isinstance(entry, dict) or entry.get("role") not in ROLES:
            raise ValueError(f"{path}: member {name!r} needs a role, one of {ROLES}")
        try:
            key = Ed25519PublicKey.from_public_bytes(_unb64(str(entry.get("public_key", ""))))
        except (ValueError, binascii.Error) as error:
            raise ValueError(f"{path}: member {name!r}: public_key is not an Ed25519 key ({error})") from None
        out[name] = Member(name, entry["role"], key)
    return out


def _read_private_key(path: Path) -> Ed25519PrivateKey:
    if not path.is_file():
        raise ValueError(f"{path}: no private key (the keyring has none for this member here)")
    mode = stat.S_IMODE(path.stat().st_mode)
    if mode & 0o077:
        raise ValueError(f"{path}: a private key must be readable by its owner only "
                         f"(mode {mode:o}; chmod 600 it)")
    try:
        return Ed25519PrivateKey.from_private_bytes(base64.b64decode(path.read_text().strip(), validate=True))
    except (ValueError, binascii.Error) as error:
        raise ValueError(f"{path}: not an Ed25519 private key ({error})") from None


class Keyring:
    """A loaded keyring: the members' public keys, and ``own``'s private key if given."""

    def __init__(self, mission: str, members: dict[str, Member], own: str | None = None,
                 private_key: Ed25519PrivateKey | None = None):
        self.mission = mission
        self.members = members
        self.own = own
        self._private_key = private_key

    @classmethod
    def load(cls, folder, own: str | None = None) -> Keyring:
        """The keyring of ``folder``; with ``own``, that member's private key too. Every
        problem (no file, bad JSON, a foreign key, a key others can read) is a
        ``ValueError`` naming the file and the problem."""
        path = Path(folder) / KEYRING_FILE
        try:
            document = json.loads(path.read_text())
        except FileNotFoundError:
            raise ValueError(f"{path}: no keyring here (make one with "
                             "python -m spectral_allocator.keyring)") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise ValueError(f"{path}: unreadable keyring ({error})") from None
        if not isinstance(document, dict) or document.get("version") != KEYRING_VERSION:
            raise ValueError(f"{path}: not a keyring of version {KEYRING_VERSION}")
        mission = document.get("mission")
        if not isinstance(mission, str) or not re.fullmatch(r"[0-9a-f]{32}", mission):
            raise ValueError(f"{path}: 'mission' must be 32 hex digits")
        members = _read_members(document, path)
        private_key = None
        if own is not None:
            if own not in members:
                raise ValueError(f"{path}: {own!r} is not a member (members: {', '.join(members)})")
            private_key = _read_private_key(Path(folder) / f"{own}.key")
            if private_key.public_key().public_bytes(Encoding.Raw, PublicFormat.Raw) != \
                    members[own].public_key.public_bytes(Encoding.Raw, PublicFormat.Raw):
                raise ValueError(f"{Path(folder) / (own + '.key')}: does not match {own!r}'s public key")
        return cls(mission, members, own, private_key)

    def signer(self) -> Signer:
        if self._private_key is None:
            raise ValueError("this keyring was loaded without a member's private key")
        return Signer(self.mission, self.own, self._private_key)

    def verifier(self, topic: str, roles) -> Verifier:
        """The verifier of one subscription to ``topic``, believing the members of ``roles``."""
        return Verifier(self, topic, tuple(roles))


def _signed_bytes(mission: str, topic: str, signer: str, counter: int, body: str) -> bytes:
    return f"{SEAL}\n{mission}\n{topic}\n{signer}\n{counter}\n".encode() + body.encode()


class Signer:
    """Seals one member's messages; its counter never repeats (thread-safe)."""

    def __init__(self, mission: str, name: str, private_key: Ed25519PrivateKey):
        self._mission = mission
        self.name = name
        self._key = private_key
        self._counter = time.time_ns()
        self._lock = threading.Lock()

    def seal(self, topic: str, body: str) -> str:
        with self._lock:
            self._counter = max(self._counter + 1, time.time_ns())
            counter = self._counter
        signature = self._key.sign(_signed_bytes(self._mission, topic, self.name, counter, body))
        return f"{SEAL} {self.name} {counter} {_b64(signature)}\n{body}"


def split_seal(text: str) -> tuple[str, int, bytes, str] | None:
    """(signer, counter, signature, body) of a sealed text; None when it is not sealed.
    A text that starts as sealed but whose header is malformed raises :class:`Refused`."""
    if not text.startswith(SEAL + " "):
        return None
    end = text.find("\n", 0, MAX_HEADER_CHARS)
    if end < 0:
        raise Refused("malformed", f"no header line within {MAX_HEADER_CHARS} characters")
    parts = text[:end].split(" ")
    if len(parts) != 4 or not _NAME.match(parts[1]) or not parts[2].isdigit() \
            or len(parts[3]) != _SIGNATURE_CHARS:
        raise Refused("malformed", f"header {text[:min(end, 80)]!r}")
    try:
        signature = _unb64(parts[3])
    except (ValueError, binascii.Error):
        raise Refused("malformed", "signature is not base64url") from None
    return parts[1], int(parts[2]), signature, text[end + 1:]


def unsealed(text: str) -> str:
    """What a message says, its seal (if any) dropped **unverified**: for readers that trust
    their source (a recorded bag, a log) or only look; never for deciding anything."""
    try:
        sealed = split_seal(text)
    except Refused:
        return text
    return text if sealed is None else sealed[3]


class Verifier:
    """Opens the sealed messages of one subscription; remembers each signer's last counter."""

    def __init__(self, keyring: Keyring, topic: str, roles: tuple[str, ...]):
        self._keyring = keyring
        self.topic = topic
        self.roles = roles
        self._last: dict[str, int] = {}

    def open(self, text: str) -> tuple[str, str]:
        """(signer, body) of a message this subscription believes, else :class:`Refused`."""
        sealed = split_seal(text)
        if sealed is None:
            raise Refused("unsigned", f"{self.topic}: a message without the team's signature")
        signer, counter, signature, body = sealed
        member = self._keyring.members.get(signer)
        if member is None:
            raise Refused("unknown signer", f"{self.topic}: {signer!r} is not in the keyring")
        if member.role not in self.roles:
            raise Refused("not allowed", f"{self.topic}: {signer!r} ({member.role}) may not publish here "
                          f"(only {'/'.join(self.roles)})")
        try:
            member.public_key.verify(signature, _signed_bytes(self._keyring.mission, self.topic,
                                                              signer, counter, body))
        except InvalidSignature:
            raise Refused("bad signature", f"{self.topic}: the signature of {signer!r} does not verify "
                          "(forged, altered, or of another mission)") from None
        last = self._last.get(signer)
        if last is not None and counter <= last:
            raise Refused("replay", f"{self.topic}: {signer!r}'s counter {counter} is not after {last}")
        self._last[signer] = counter
        return signer, body
