"""The MDF4 reader's child process: ``python -m tuner.runs.mdf_child FILE OUT`` reads FILE and
pickles the result into OUT (see ``mdf_log.read_mdf``). A module of its own, so that running
it does not re-execute a module the package has already imported."""

import sys

from tuner.runs.mdf_log import _child_main

if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1], sys.argv[2]))
