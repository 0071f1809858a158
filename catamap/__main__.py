import sys

from catamap.cli import entry

sys.exit(entry())
