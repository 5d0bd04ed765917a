"""The runner's lifecycle manager: brings the coordinator up through its standard services.

What nav2_lifecycle_manager does for the nodes of its ``node_names``, for the one managed
node of a mission: the coordinator is started with ``autostart:=false``
(:func:`~ppo_explorer.launch.mission_plan.build_commands`) and, every time its process
starts (the first start, the ``--restart-coordinator-at`` drill, a respawn), this asks
``/coordinator/get_state`` (lifecycle_msgs/srv/GetState) and moves it on with
``/coordinator/change_state`` (lifecycle_msgs/srv/ChangeState): unconfigured ->
configure, inactive -> activate, until GetState says active. A configure or activate
that the node refuses ends the mission with the reason (the node's log says why).

Non-blocking: :meth:`LifecycleBringUp.step` runs every turn of the runner's loop, which
spins the monitor node that owns the clients, so the loop's supervision and drills go
on meanwhile. A request that has no answer within ``RETRY_S`` (sent to a coordinator
that died, or to one not yet matched) is dropped and the state asked again: every step
follows the state the node reports, so asking twice is harmless.
"""

from __future__ import annotations

#: A lifecycle request unanswered for this long (wall s) is dropped and the state asked again.
RETRY_S = 5.0


class LifecycleBringUp:
    """Drives the lifecycle node ``target`` to active (see the module docstring).

    ``node``: the runner's node that owns the service clients; ``prog``: the prefix of
    printed lines; ``seal_text``: with a keyring, the launcher's signing (each request
    carries a token it signed, :func:`~spectral_allocator.ros.signing.lifecycle_token`).
    :attr:`active` is True once GetState said active since the last :meth:`started`;
    :attr:`transitions` records each (``{"transition", "success", "wall_s"}``).
    """

    def __init__(self, node, target: str = "coordinator", prog: str = "mission", seal_text=None):
        from lifecycle_msgs.msg import State, Transition
        from lifecycle_msgs.srv import ChangeState, GetState

        self.target, self.prog = target, prog
        # With a keyring the coordinator serves only requests its manager signed.
        self._seal_text = seal_text
        self._node = node
        self._change = node.create_client(ChangeState, f"/{target}/change_state")
        self._get = node.create_client(GetState, f"/{target}/get_state")
        self._ChangeState, self._GetState = ChangeState, GetState
        # Primary state -> (transition to request, its label); None: nothing (or wait).
        self._next = {State.PRIMARY_STATE_UNCONFIGURED: (Transition.TRANSITION_CONFIGURE, "configure"),
                      State.PRIMARY_STATE_INACTIVE: (Transition.TRANSITION_ACTIVATE, "activate")}
        self._active_id, self._finalized_id = State.PRIMARY_STATE_ACTIVE, State.PRIMARY_STATE_FINALIZED
        self.active = True      # nothing to bring up before the first start
        self.transitions: list[dict] = []
        self._pending = None    # (what, client, future, sent at wall s)

    def started(self) -> None:
        """The target's process was (re)started: bring it up from its state."""
        self.active = False
        self._drop()

    def step(self, wall: float) -> str | None:
        """One turn; the reason the mission must end (a transition refused), else None."""
        if self.active:
            return None
        if self._pending is not None:
            what, _client, future, sent = self._pending
            if not future.done():
                if wall - sent > RETRY_S:
                    self._drop()
                return None
            self._pending = None
            result = future.result()
            if what == "get_state":
                return self._on_state(result.current_state, wall)
            self.transitions.append({"transition": what, "success": bool(result.success),
                                     "wall_s": round(wall, 2)})
            if not result.success:
                return (f"{self.target}: lifecycle transition {what} failed "
                        f"(/{self.target}/change_state); see its log")
        if self._get.service_is_ready():
            self._send("get_state", self._get, self._GetState.Request(), wall)
        return None

    def _on_state(self, state, wall: float) -> str | None:
        if state.id == self._active_id:
            self.active = True
            print(f"{self.prog}: {self.target} is active (lifecycle: "
                  f"{', '.join(t['transition'] for t in self.transitions[-2:]) or 'autostarted'})",
                  flush=True)
            return None
        if state.id == self._finalized_id:
            return f"{self.target}: lifecycle state {state.label}: it will not become active"
        step = self._next.get(state.id)
        if step is not None and self._change.service_is_ready():
            request = self._ChangeState.Request()
            request.transition.id = step[0]
            if self._seal_text is not None:
                from spectral_allocator.ros.signing import lifecycle_token

                request.transition.label = lifecycle_token(self._seal_text, f"/{self.target}", step[1])
            self._send(step[1], self._change, request, wall)
        return None    # a transition in progress, or the service not matched yet: ask again

    def _send(self, what: str, client, request, wall: float) -> None:
        self._pending = (what, client, client.call_async(request), wall)

    def _drop(self) -> None:
        if self._pending is not None:
            _what, client, future, _sent = self._pending
            client.remove_pending_request(future)
            self._pending = None


__all__ = ["RETRY_S", "LifecycleBringUp"]
