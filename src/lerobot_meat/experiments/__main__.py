"""`python -m lerobot_meat.experiments`: the `lerobot-meat-experiment` command."""

import sys

from lerobot_meat.experiments.cli import main

sys.exit(main())
