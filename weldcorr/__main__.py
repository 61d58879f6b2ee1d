import sys

from weldcorr.cli import main

sys.exit(main())
