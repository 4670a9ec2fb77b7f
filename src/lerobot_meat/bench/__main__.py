"""`python -m lerobot_meat.bench`: the `lerobot-meat-bench` command."""

import sys

from lerobot_meat.bench.cli import main

sys.exit(main())
