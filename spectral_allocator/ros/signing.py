"""The mission keyring on the wire: a node seals the team messages it publishes and opens,
before anything parses them, the ones it takes (:mod:`spectral_allocator.core.keyring`).

Every team node declares two parameters (:data:`PARAMETERS`): ``keyring``, the keyring's
folder, and ``key_name``, its member name there (default: the node's own, a robot's id,
``coordinator`` or ``world``). Without a keyring a node runs unsigned, as a team on a
trusted network does, and says so at start-up: anyone on the ROS domain can then speak
for the team.

Which members may publish on a topic comes from the topic table's publishers
(:mod:`spectral_allocator.ros.topics`): ``/allocation`` only a coordinator, ``/progress``
only an agent, and an agent only for itself (the ``robot`` of a robot's message is its
signer). A refused message never reaches the node's callback: it is counted by reason
(:attr:`TeamSigning.refused`) and logged at most once per :data:`LOG_PERIOD_S` per reason.
"""

from __future__ import annotations

import json
import time
from collections import Counter

from std_msgs.msg import String

from spectral_allocator.core.keyring import ROLES, Keyring, Refused, unsealed
from spectral_allocator.ros.mission_messages import head_robot

PARAMETERS = (
    ("keyring", "", "folder of the mission keyring (keyring.json and this node's KEY_NAME.key, "
                    "python -m spectral_allocator.keyring): team messages are signed and only the "
                    "team's are believed; '' = unsigned, anyone on the ROS domain can forge them"),
    ("key_name", "", "this node's member name in the keyring; '' = the node's own (robot id, "
                     "coordinator, world)"),
)
#: The map input's parameter (coordinator and agents; ros.map_digest).
MAP_PARAMETERS = (
    ("signed_maps", False, "take a /map only once the team's world has vouched for it with a signed "
                           "digest on /map_digest (needs keyring; a map of anyone else is refused)"),
)

#: Seconds between two log lines of refusals of one reason on one topic.
LOG_PERIOD_S = 5.0

UNSIGNED_WARNING = ("no keyring (parameter keyring is ''): team messages are neither signed nor "
                    "verified, so anyone on this ROS domain can forge them; make one with "
                    "python -m spectral_allocator.keyring")


#: What a lifecycle request's token is signed for (:func:`lifecycle_token`).
LIFECYCLE_TOPIC = "lifecycle"


def lifecycle_token(seal_text, node: str, transition: str) -> str:
    """The ``transition.label`` of a signed ``ChangeState`` request: ``{"node", "transition"}``
    (the node's fully qualified name, the transition's label) sealed by the team's manager;
    ``seal_text``: its :meth:`TeamSigning.seal_text`."""
    return seal_text(LIFECYCLE_TOPIC, json.dumps({"node": node, "transition": transition}))


def topic_roles(topic) -> tuple[str, ...]:
    """The keyring roles that may publish on ``topic`` (a :class:`~spectral_allocator.ros.topics.Topic`)."""
    return tuple(role for role in topic.publishers if role in ROLES)


class TeamSigning:
    """One node's keyring: ``seal`` before publishing a team message, ``opened(callback)``
    around the callback of a team subscription.

    ``keyring``: the folder ('' = unsigned); ``key_name``: this node's member (its role
    must be ``role``). A keyring that cannot be loaded is a ``ValueError`` naming the
    problem, so the node refuses to start rather than run unsigned by mistake.
    """

    def __init__(self, logger, keyring: str, key_name: str, *, role: str):
        self._logger = logger
        self.keyring = None
        self._signer = None
        self.refused: Counter = Counter()   # (topic, reason) -> messages refused
        self._logged: dict[tuple, float] = {}
        if not keyring:
            logger.warning(UNSIGNED_WARNING)
            return
        loaded = Keyring.load(keyring, own=key_name)
        member = loaded.members[key_name]
        if member.role != role:
            raise ValueError(f"keyring: {key_name!r} is a member of role {member.role!r}; this node's "
                             f"role is {role!r}")
        self.keyring, self._signer = loaded, loaded.signer()
        logger.info(f"keyring {keyring}: signing as {key_name!r} ({role}); "
                    f"{len(loaded.members)} members believed")

    @property
    def signed(self) -> bool:
        return self.keyring is not None

    def seal(self, topic, msg: String) -> String:
        """``msg`` with its text sealed for ``topic`` (unchanged when unsigned)."""
        if self._signer is not None:
            msg.data = self._signer.seal(topic.name, msg.data)
        return msg

    def opened(self, topic, callback, *, own_robot: bool = False):
        """``callback`` behind the keyring: it gets only messages the keyring believes, with
        the seal taken off. ``own_robot``: the message's ``robot`` must be its signer. The
        wrapper passes on whatever else the subscription hands over (a batched one's wait)."""
        if self.keyring is None:
            return lambda msg, *rest: callback(_unsealed(msg), *rest)
        verifier = self.keyring.verifier(topic.name, topic_roles(topic))

        def believed(msg, *rest):
            try:
                signer, body = verifier.open(msg.data)
                if own_robot and head_robot(body) != signer:
                    raise Refused("not its own", f"{topic.name}: {signer!r} signed a message for "
                                  f"{head_robot(body)!r}")
            except Refused as refusal:
                self._refuse(topic.name, refusal)
                return None
            return callback(String(data=body), *rest)
        return believed

    def seal_text(self, topic: str, text: str) -> str:
        """``text`` sealed for ``topic`` (a control request's token; unchanged when unsigned)."""
        return text if self._signer is None else self._signer.seal(topic, text)

    def control_opener(self, topic: str, roles=("launcher",)):
        """A verifier of the control requests of ``topic`` (a service's tokens): their
        ``open(text) -> (signer, body)`` refuses with :class:`Refused`; each refusal is
        counted and logged as a message's is. None when unsigned."""
        if self.keyring is None:
            return None
        verifier = self.keyring.verifier(topic, tuple(roles))

        def opened(text: str) -> tuple[str, str]:
            try:
                return verifier.open(text)
            except Refused as refusal:
                self._refuse(topic, refusal)
                raise
        return opened

    def publisher(self, node, topic, name: str, qos=None) -> SealedPublisher:
        """``node``'s String publisher on ``name`` for ``topic``, sealing what it publishes."""
        return SealedPublisher(node.create_publisher(String, name, qos or topic.profile), self, topic)

    def subscribe(self, node, topic, name: str, callback, qos=None, *, own_robot: bool = False, **kwargs):
        """``node``'s String subscription on ``name`` for ``topic``, behind the keyring."""
        return node.create_subscription(String, name, self.opened(topic, callback, own_robot=own_robot),
                                        qos or topic.profile, **kwargs)

    def _refuse(self, topic: str, refusal: Refused) -> None:
        key = (topic, refusal.reason)
        self.refused[key] += 1
        now = time.monotonic()
        if now - self._logged.get(key, -LOG_PERIOD_S) >= LOG_PERIOD_S:
            self._logged[key] = now
            self._logger.warning(f"refused ({self.refused[key]} so far of this kind): {refusal}")

    def summary(self) -> str:
        """One line for diagnostics: signed or not, and the refusals so far."""
        if self.keyring is None:
            return "unsigned: team messages are not verified"
        refused = sum(self.refused.values())
        kinds = ", ".join(f"{topic} {reason}: {n}" for (topic, reason), n in sorted(self.refused.items()))
        return f"signed as {self.keyring.own!r}; {refused} refused" + (f" ({kinds})" if kinds else "")


class SealedPublisher:
    """A String publisher that seals each message with its node's key (rclpy's publisher
    otherwise: its ``topic_name``, counts and ``destroy`` are the wrapped one's)."""

    def __init__(self, publisher, signing: TeamSigning, topic):
        self.publisher, self._signing, self._topic = publisher, signing, topic

    def publish(self, msg: String) -> None:
        self.publisher.publish(self._signing.seal(self._topic, msg))

    def __getattr__(self, name):
        return getattr(self.publisher, name)


def _unsealed(msg: String) -> String:
    """An unsigned node takes a sealed message too (a mixed team), its seal dropped unverified."""
    body = unsealed(msg.data)
    return msg if body is msg.data else String(data=body)
