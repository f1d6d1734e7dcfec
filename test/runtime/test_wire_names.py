"""Names on the wire, read back from DDS discovery (not from our own name functions)."""

from __future__ import annotations

from cyclonedds.builtin import (
    BuiltinDataReader,
    BuiltinTopicDcpsPublication,
    BuiltinTopicDcpsSubscription,
)
from cyclonedds.domain import DomainParticipant

from tube_modal_ros.runtime import api
from tube_modal_ros.runtime.interfaces import msg, srv


def _discovered(participant: DomainParticipant, topic: object) -> set[tuple[str, str]]:
    reader = BuiltinDataReader(participant, topic)
    return {(s.topic_name, s.type_name) for s in reader.take(N=1000)}


def test_topic_service_and_type_names_follow_ros2(graph) -> None:
    node = graph.node("plant_sim", "tube")
    node.create_publisher(msg.SignalBlock, "displacement", api.SIGNAL)
    node.create_subscription(msg.SectionGains, "~/gains", lambda m: None, 10)
    node.create_service(srv.SetGains, "set_gains", lambda q, r: r)
    node.create_client(srv.RunSweep, "/tube/run_sweep")
    observer = DomainParticipant(graph.domain_id)
    wanted_pubs = {
        ("rt/tube/displacement", "tube_modal_ros::msg::dds_::SignalBlock_"),
        ("rr/tube/set_gainsReply", "tube_modal_ros::srv::dds_::SetGains_Response_"),
        ("rq/tube/run_sweepRequest", "tube_modal_ros::srv::dds_::RunSweep_Request_"),
    }
    wanted_subs = {
        ("rt/tube/plant_sim/gains", "tube_modal_ros::msg::dds_::SectionGains_"),
        ("rq/tube/set_gainsRequest", "tube_modal_ros::srv::dds_::SetGains_Request_"),
        ("rr/tube/run_sweepReply", "tube_modal_ros::srv::dds_::RunSweep_Response_"),
    }
    pubs: set[tuple[str, str]] = set()
    subs: set[tuple[str, str]] = set()

    def seen() -> bool:
        pubs.update(_discovered(observer, BuiltinTopicDcpsPublication))
        subs.update(_discovered(observer, BuiltinTopicDcpsSubscription))
        return wanted_pubs <= pubs and wanted_subs <= subs

    assert graph.spin_until(seen, 10), (pubs, subs)
