"""The device nodes on an instrument as ROS 2 managed (lifecycle) nodes.

With an instrument, ``amplifier`` and ``sensor`` follow the lifecycle ros2_control's hardware
interfaces follow: ``configure`` opens and configures the device with its outputs at 0 V,
``activate`` accepts streams, ``deactivate`` ramps the outputs to 0 V and stops, ``cleanup``
and ``shutdown`` release the device. A fault of the device in a stream (an underrun, an
overrun, a lost connection) is a deactivation that fails with ERROR: the node goes through
``errorprocessing`` (the device released, outputs at 0 V) to ``unconfigured``. With
``instrument.autostart`` (the default) the node configures and activates itself at start,
and again after a fault; without it, it waits unconfigured for ``ros2 lifecycle set`` or a
lifecycle manager. Under rclpy this is rclpy's ``LifecycleNodeMixin``; on the DDS runtime
:mod:`..runtime.dds.lifecycle`, with the same services and transition events.
"""

from __future__ import annotations

from typing import Any

from ..errors import TubeModalError
from ..runtime import api

__all__ = ["ManagedDevice"]

SUCCESS = api.TransitionCallbackReturn.SUCCESS
FAILURE = api.TransitionCallbackReturn.FAILURE
ERROR = api.TransitionCallbackReturn.ERROR


class ManagedDevice(api.LifecycleNodeMixin):  # type: ignore[misc]
    """Mixed into a device node: the lifecycle of its instrument part (``self.part``)."""

    part: Any = None
    autostart = True
    _faulted = False

    def start_lifecycle(self, part: Any, group: Any) -> None:
        """Serve the lifecycle of ``part``; with autostart, configure and activate now
        (a refused setting then stops the node: it raises)."""
        self.part = part
        self.autostart = bool(part.params.autostart)
        api.LifecycleNodeMixin.__init__(self, callback_group=group)
        if self.autostart:
            part.configure()  # a refused setting: the node does not start
            self._up()

    def _up(self) -> None:
        node: Any = self
        for step in (self.trigger_configure, self.trigger_activate):
            outcome = step()
            if outcome != SUCCESS:
                node.get_logger().error(
                    f"the instrument did not come up: {self.lifecycle_label()}"
                )
                return

    def lifecycle_label(self) -> str:
        """The lifecycle state the node is in."""
        state = self._state_machine.current_state if hasattr(self, "_state_machine") else None
        if state is not None:
            return str(state[1])
        return str(self.current_state.label)

    def device_fault(self) -> None:
        """A fault in a stream: through errorprocessing to unconfigured (outputs at 0 V);
        with autostart, up again."""
        if self.lifecycle_label() != "active":
            return
        self._faulted = True
        try:
            self.trigger_deactivate()
        except Exception as exc:  # the state changed under it: the fault is reported anyway
            node: Any = self
            node.get_logger().warning(f"lifecycle: {type(exc).__name__}: {exc}")
        finally:
            self._faulted = False
        if self.autostart and self.lifecycle_label() == "unconfigured":
            node = self
            node.get_logger().info("configuring and activating the instrument again")
            self._up()

    # transitions ------------------------------------------------------------------------
    def on_configure(self, state: Any) -> Any:
        node: Any = self
        try:
            self.part.configure()
        except TubeModalError as exc:
            node.get_logger().error(f"configure refused: {exc}")
            node.health.warn("configure", str(exc))
            return FAILURE
        node.get_logger().info("instrument configured, outputs at 0 V")
        return SUCCESS

    def on_activate(self, state: Any) -> Any:
        self.part.activate()
        return SUCCESS

    def on_deactivate(self, state: Any) -> Any:
        if self._faulted:
            return ERROR  # the fault is handled in errorprocessing
        self.part.deactivate()
        return SUCCESS

    def on_cleanup(self, state: Any) -> Any:
        self.part.cleanup()
        return SUCCESS

    def on_shutdown(self, state: Any) -> Any:
        self.part.cleanup()
        return SUCCESS

    def on_error(self, state: Any) -> Any:
        self.part.cleanup()  # outputs to 0 V where the device still answers
        return SUCCESS
