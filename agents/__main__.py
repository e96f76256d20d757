import sys

from agents.process import main

sys.exit(main())
