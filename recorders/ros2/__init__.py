"""ROS 2 bags in and out (``docs/ros2.md``): ``bbs import`` and ``bbs export``.

    from recorders.ros2 import import_bag, export_bag
    import_bag("run_bag/", "twist_mux.yaml", "run.mcap")

Read and written with ``rosbags`` (pure Python, no ROS install): rosbag2 directories, bare
MCAP and SQLite ``.db3`` storage files, and ROS 1 ``.bag`` files on the way in.
"""

from .bagin import ImportReport, import_bag
from .bagout import export_bag
from .config import MuxConfig, load_config
from .errors import BagError, MuxConfigError

__all__ = [
    "BagError",
    "ImportReport",
    "MuxConfig",
    "MuxConfigError",
    "export_bag",
    "import_bag",
    "load_config",
]
