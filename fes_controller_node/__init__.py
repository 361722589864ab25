"""FES controller core (inverse dynamic model, strategies); ROS node shell in node.py."""
