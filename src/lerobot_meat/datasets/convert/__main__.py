import sys

from lerobot_meat.datasets.convert.cli import main

sys.exit(main())
