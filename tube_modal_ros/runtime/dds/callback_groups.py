"""Callback groups, as ``rclpy.callback_groups``: which callbacks may run at once."""

from __future__ import annotations

__all__ = ["CallbackGroup", "MutuallyExclusiveCallbackGroup", "ReentrantCallbackGroup"]


class CallbackGroup:
    """Callbacks of one group run one at a time unless the group is reentrant."""

    reentrant = False


class MutuallyExclusiveCallbackGroup(CallbackGroup):
    """At most one callback of the group runs at any time (the default group's kind)."""


class ReentrantCallbackGroup(CallbackGroup):
    """Callbacks of the group may run in parallel in a multi-threaded executor."""

    reentrant = True
