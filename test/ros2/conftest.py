"""Fixtures of the ROS 2 tests: the tree of each distribution and a session per test."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from ros2_session import DISTROS, Ros2Session, Ros2Tree, tree

from tube_modal_ros.runtime.domains import lease_domain


@pytest.fixture(params=DISTROS, scope="session")
def ros2_tree_fixture(request: pytest.FixtureRequest) -> Ros2Tree:
    """The ROS 2 tree of one distribution, with this package built against it."""
    return tree(request.param)


@pytest.fixture
def ros2(ros2_tree_fixture: Ros2Tree) -> Iterator[Ros2Session]:
    """A session on a private domain; its processes end with the test."""
    lease = lease_domain()
    session = Ros2Session(ros2_tree_fixture, lease.domain_id)
    try:
        yield session
    finally:
        session.close()
        lease.release()
