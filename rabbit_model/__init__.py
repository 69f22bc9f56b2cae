"""RABBIT as built and the contract of its generated code: imported by build time (codegen/,
gaitopt/) and run time (rabbit_cbf/) alike, importing neither (numpy at most, no casadi).

    parameters.py  RABBIT's physical parameters (compiled into the generated C)
    state.py       the state layout: coordinates, indices, parameter and QP row names
    contract.py    what codegen writes and the runtime loader checks: the CasADi pin, the
                   codegen input files and their hashes, the model hash of the gait files
"""
