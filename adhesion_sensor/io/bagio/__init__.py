"""rosbag2 reading and writing with the pure-Python ``rosbags`` library (no rclpy), one module
per job: ``messages`` (type and topic names, the typestore with the ``adhesion_msgs`` types,
stamps, message constructors), ``codec`` (the CDR codec: bulk encoding of fixed layouts,
JointState decoding one by one or in blocks), ``writing`` (BagWriter) and ``reading`` (bags
to messages, BagError). This face hands on every public name: callers write
``from adhesion_sensor.io.bagio import read_topics``.
"""

from adhesion_sensor.io.bagio.codec import *  # noqa: F403
from adhesion_sensor.io.bagio.messages import *  # noqa: F403
from adhesion_sensor.io.bagio.reading import *  # noqa: F403
from adhesion_sensor.io.bagio.writing import *  # noqa: F403
