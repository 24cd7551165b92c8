"""`ray start` for a cluster that lives on loopback only (python loopback.py start ...).

Ray turns 127.0.0.1 into the host's routable address, except when clusters are switched off
(RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0), and then refuses to start a second node. This starts a
node with clusters allowed and every address of its own the loopback one; the node's processes
inherit the switch, so they too name 127.0.0.1.
"""

import os
import sys

import ray._private.ray_constants  # noqa: F401  (reads the switch now: clusters allowed)
import ray._private.services as services

services.get_node_ip_address = lambda address=None: "127.0.0.1"
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"

from ray.scripts.scripts import main  # noqa: E402

sys.exit(main())
