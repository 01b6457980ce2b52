import sys

from jaxchair.cli import main

sys.exit(main())
