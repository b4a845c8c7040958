"""``python -m pfpa_blocks.rig.protocol``: write or check the C header, rewrite the docs'
message tables (layer ``rig``)."""
import sys

from .generate import main

sys.exit(main())
