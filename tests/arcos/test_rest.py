"""``arcos.rest.brake_to_rest``: the one stop-and-wait before ENABLE 0 (client close, the
daemon's stop and hold paths), on the lockstep robot's virtual clock."""

from __future__ import annotations

from powerbot.arcos.rest import at_rest, brake_to_rest

from ..support import lockstep_session


def _moving_session(sent: list[str]):
    s = lockstep_session(enable=True, settle_s=0.3,
                         client_kw={"on_tx": lambda data, t, what: sent.append(what)})
    s.client.set_velocity(0.6, 0.0)
    s.client.poll(2.0)
    st = s.client.state
    assert st is not None and not at_rest(st)
    return s


def test_brakes_a_moving_robot_to_rest_on_a_fresh_sip() -> None:
    sent: list[str] = []
    s = _moving_session(sent)
    t0 = s.clock.now()
    n = len(sent)
    assert brake_to_rest(s.client, s.clock, 5.0)
    st = s.client.state
    assert st is not None and at_rest(st) and st.t_s > t0
    assert sent[n] == "stop"                      # one stop command first
    assert s.clock.now() - t0 < 5.0
    s.client.close()


def test_a_robot_at_rest_is_left_alone_unless_fresh_is_asked() -> None:
    sent: list[str] = []
    s = lockstep_session(enable=True, settle_s=0.5,
                         client_kw={"on_tx": lambda data, t, what: sent.append(what)})
    n = len(sent)
    assert brake_to_rest(s.client, s.clock, 5.0, fresh=False)
    assert "stop" not in sent[n:]                 # nothing sent: already at rest
    t0 = s.clock.now()
    assert brake_to_rest(s.client, s.clock, 5.0)  # fresh: a stop, then a SIP after it
    assert "stop" in sent[n:]
    st = s.client.state
    assert st is not None and st.t_s > t0
    s.client.close()


def test_times_out_when_the_robot_does_not_stop_and_goes_on_after_an_interrupt() -> None:
    sent: list[str] = []
    s = _moving_session(sent)
    interrupts: list[int] = []

    class Stubborn:
        """The session's client, whose stop is ignored and whose first poll is interrupted."""

        state = property(lambda self: s.client.state)
        is_connected = True

        def stop(self) -> None:
            pass                                  # the robot keeps its 0.6 m/s

        def poll(self, timeout_s: float = 0.0) -> object:
            if not interrupts:
                interrupts.append(1)
                raise KeyboardInterrupt
            return s.client.poll(timeout_s)

    t0 = s.clock.now()
    assert not brake_to_rest(Stubborn(), s.clock, 1.0, on_interrupt=lambda: None)
    assert interrupts == [1] and s.clock.now() - t0 >= 1.0 - 1e-9
    s.client.close()
