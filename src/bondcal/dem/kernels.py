"""The numba kernels of the built-in engine, in one namespace.

Written by hand because no maintained library does EDEM's "Hertz-Mindlin with bonding" inside
one compiled, batched call; docs/engine.md gives the physics. Kernels take only numbers and
arrays; :mod:`bondcal.dem.compression` is the glue. One idea a module:

* :mod:`bondcal.dem.state`        the layout of the state arrays (``kin``, ``body``, ``plat``...);
* :mod:`bondcal.dem.neighbours`   the cell-list search and the Verlet list;
* :mod:`bondcal.dem.bond`         the parallel bond (paper eq. 1-3) and its EDEM-legacy switches;
* :mod:`bondcal.dem.contact`      Hertz-Mindlin contacts, sphere-sphere and sphere-platen;
* :mod:`bondcal.dem.integration`  the forces of a step and the velocity-Verlet step;
* :mod:`bondcal.dem.driver`       the compression test as one compiled call, batched.

numba's cache checks only the file that defines a function, not the files of the functions it
calls; :mod:`bondcal.dem` therefore clears the cached kernels whenever any of these files
changes (see its ``__init__``).
"""

from .bond import (
    N_BOND_STATE,
    PAIR_BOND,
    PAIR_COLS,
    PAIR_STATUS,
    bond_energy,
    bond_forces,
    bond_state_rows,
    new_bond_state,
    new_bond_work,
)
from .contact import contact_forces, platen_forces
from .driver import (
    C_BROKEN,
    C_FBOT,
    C_FTOP,
    C_KE,
    C_TRAVEL,
    C_WORK,
    F_SETTLE_KE,
    F_SETTLE_STEPS,
    F_SETTLE_VMAX,
    F_Z_BOTTOM,
    F_Z_TOP0,
    N_OUT,
    N_OUTF,
    N_REC_COLS,
    O_BONDS_FORMED,
    O_BONDS_LATER,
    O_CONTACT_REC,
    O_NBROKEN,
    O_NREC,
    O_NSNAP,
    O_PEAK_REC,
    O_REBUILDS,
    O_SETTLE_BROKEN,
    O_STATUS,
    O_STEPS,
    ST_CRUSHED,
    ST_ENERGY,
    ST_ESCAPE,
    ST_FULL,
    ST_NAN,
    ST_NO_CRUSH,
    ST_RUNNING,
    compress_point,
)
from .integration import compute_forces, kinetic_energy, list_reach, make_body, step
from .neighbours import bonded_pairs, build_neighbours
from .state import II, IM, N_META, PFB, PFT, PVZT, PZB, PZT, ROLL, SKIN_FRACTION, F, M, R, T, V, W, X

__all__ = [
    "C_BROKEN", "C_FBOT", "C_FTOP", "C_KE", "C_TRAVEL", "C_WORK", "F", "F_SETTLE_KE", "F_SETTLE_STEPS",
    "F_SETTLE_VMAX", "F_Z_BOTTOM", "F_Z_TOP0", "II", "IM", "M", "N_BOND_STATE", "N_META", "N_OUT", "N_OUTF",
    "N_REC_COLS", "O_BONDS_FORMED", "O_BONDS_LATER", "O_CONTACT_REC", "O_NBROKEN", "O_NREC", "O_NSNAP",
    "O_PEAK_REC", "O_REBUILDS", "O_SETTLE_BROKEN", "O_STATUS", "O_STEPS", "PAIR_BOND", "PAIR_COLS",
    "PAIR_STATUS", "PFB", "PFT", "PVZT", "PZB", "PZT", "R", "ROLL", "SKIN_FRACTION", "ST_CRUSHED",
    "ST_ENERGY", "ST_ESCAPE", "ST_FULL", "ST_NAN", "ST_NO_CRUSH", "ST_RUNNING", "T", "V", "W", "X",
    "bond_energy", "bond_forces", "bond_state_rows", "new_bond_state", "new_bond_work", "bonded_pairs", "build_neighbours", "compress_point",
    "compute_forces", "contact_forces", "kinetic_energy", "list_reach", "make_body", "platen_forces", "step",
]
