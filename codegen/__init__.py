"""Build-time code generation for rabbit_cbf (imports casadi; never imported at run time).

`modules()` lists every C module that `python -m codegen` (make codegen) emits. codegen/ writes
C only: it reads RABBIT and the contract of the generated code from rabbit_model/ and imports
nothing from the runtime (rabbit_cbf/) or the gait optimisers (gaitopt/; tests/test_layout.py).
"""

from __future__ import annotations


def modules() -> dict:
    """{C module name: [casadi.Function]}: everything compiled into generated/."""
    from codegen.model import model_functions
    from codegen.outputs import virtual_constraint_functions
    from codegen.qp import qp_functions
    from codegen.simulation import simulation_functions

    model = model_functions()
    by_name = {f.name(): f for f in model}
    control = virtual_constraint_functions(by_name["mass_matrix"], by_name["bias"],
                                           by_name["friction"])
    control += qp_functions(by_name["mass_matrix"], by_name["bias"], by_name["friction"],
                            by_name["stance_force"])
    return {"rabbit_model": model, "rabbit_control": control,
            "rabbit_sim": simulation_functions(by_name)}


def all_functions() -> list:
    return [f for functions in modules().values() for f in functions]
