"""The ``main()`` body every node of this project shares (ros2 demos pattern)."""

import rclpy
from rclpy.executors import ExternalShutdownException


def spin_node(make_node, argv, *, name: str) -> None:
    """Init rclpy with ``argv``, build the node, spin it until Ctrl-C or shutdown.

    A ``ValueError`` while building the node (an invalid parameter value) ends
    the process with ``name: reason`` instead of a traceback.
    """
    rclpy.init(args=argv)
    node = None
    try:
        try:
            node = make_node()
        except ValueError as error:
            raise SystemExit(f"{name}: {error}") from None
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
