"""What the run shows others: MQTT topics and the operator's terminal view."""

from gcs_bridge.publishing.mqtt import MqttPublisher, NullPublisher, Publisher
from gcs_bridge.publishing.view import LiveView, ViewSources

__all__ = ["LiveView", "MqttPublisher", "NullPublisher", "Publisher", "ViewSources"]
