"""``python -m tube_modal_ros.cli``: the ``tube-modal`` command."""

import sys

from . import main

sys.exit(main())
