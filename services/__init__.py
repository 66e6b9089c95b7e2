"""rssiloc services. Each sub-package is one independent service; they share only `schemas` and `services.runtime`.

pymavlink reads MAVLINK20 once, when mavutil is first imported, to choose its wire protocol; without it mavutil
may try to regenerate a dialect inside site-packages. This package is imported before any service module, so this
is the one place where the process environment is set, once, at start-up.
"""

import os

os.environ.setdefault("MAVLINK20", "1")
