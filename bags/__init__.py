"""MCAP recording, replay and inspection in the layout of rosbag2's MCAP storage (Jazzy).

* :mod:`bags.msgdefs`  - full ``ros2msg`` definitions (as rosbag2 writes them), type hashes.
* :mod:`bags.writer`   - :class:`~bags.writer.BagWriter` (no rclpy).
* :mod:`bags.reader`   - :func:`~bags.reader.open_bag`, :class:`~bags.reader.BagError`,
  :func:`~bags.reader.recover` (no rclpy at import).
* :mod:`bags.recorder` - ``fes-record`` (rclpy node, raw subscriptions).
* :mod:`bags.replay`   - ``fes-replay`` (like ``ros2 bag play``).
* :mod:`bags.info`     - ``fes-bag-info`` (like ``ros2 bag info``).
"""
