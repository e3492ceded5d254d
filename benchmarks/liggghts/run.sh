#!/bin/sh
# ./run.sh bed e4 | ./run.sh fill | ./run.sh drum sphere [--lattice] ... (see run.py)
exec python3 "$(dirname "$0")/run.py" "$@"
