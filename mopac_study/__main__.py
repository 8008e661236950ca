import sys

from mopac_study.study import main

sys.exit(main())
