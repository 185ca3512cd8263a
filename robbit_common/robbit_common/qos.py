"""QoS profiles from the topic contract (robbit_common.topics): one place says what a topic's
reliability and durability are; publishers and subscribers choose only the history depth."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from robbit_common.topics import BY_NAME


def contract_qos(topic: str, depth: int) -> QoSProfile:
    """The contract's QoS of ``topic`` (as listed in robbit_common.topics), keep-last ``depth``."""
    spec = BY_NAME[topic]
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE
        if spec.reliability == 'reliable'
        else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if spec.durability == 'transient_local'
        else DurabilityPolicy.VOLATILE,
    )
