"""Gait optimisation (build time: CasADi + IPOPT on the symbolic model of codegen/): designs
the gaits shipped in rabbit_cbf/gaits/. Never imported at run time, and not a codegen input
(it writes gait files, not C).

    design.py   the step NLP (`StepNlp`) and the nominal gait     python -m gaitopt.design
    design_cli.py  its command line (--step-length, --speed, the bounds)
    library.py  the step-to-step gait library                    python -m gaitopt.library
    sweep.py    the library's grids, bounds, solve cache and worker processes
    crouch.py   the crouched gait families (ceiling, obstacle)   python -m gaitopt.crouch

It imports codegen (the model), rabbit_model (RABBIT, the model hash) and, from the runtime,
only `rabbit_cbf.files.outputs` (the files are written whole or not at all, through its
`publish_file`).
"""
