import sys

from catamap.cli import main

sys.exit(main())
