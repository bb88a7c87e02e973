"""tests/interop flies real PX4 SITL and runs only under ``make interop``
(``GROUNDCTL_INTEROP=1``); ``make test`` stays independent of PX4."""

import os

collect_ignore = [] if os.environ.get("GROUNDCTL_INTEROP") == "1" else ["interop"]
