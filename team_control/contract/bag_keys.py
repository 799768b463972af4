"""The keys of the custom data a flight's bag holds (metadata.yaml ``custom_data``)."""

CUSTOM_SCENARIO = 'team_control.scenario'
"""The scenario file's text, as flown."""
CUSTOM_MODE = 'team_control.mode'
"""The flight's mode: ``lockstep``, ``realtime`` or ``external``."""
CUSTOM_VERSION = 'team_control.version'
"""The version of team_control that recorded the bag."""
CUSTOM_MISSING = 'team_control.missing'
"""The recorder's check at close: JSON {topic: steps missing} (``{}``: nothing missing)."""
METADATA = 'metadata.yaml'
"""The rosbag2 metadata file of a bag directory."""
