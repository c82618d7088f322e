"""The numeric equations of motion: one interface, two forms, shared by Model and AppellMethod.

:mod:`appell.mechanics.numeric` is where the explicit/implicit choice is made
(:func:`~appell.mechanics.numeric.numeric_equations`); a :class:`~appell.models.base.Model`
delegates its numerics to it, and :class:`~appell.mechanics.AppellMethod` evaluates its own
generated code through the same interface. :mod:`appell.codegen.kernel` gives the kernel
source as a separate object.
"""

from __future__ import annotations

import numpy as np
import pytest

from appell.codegen.kernel import KernelSource, model_kernel
from appell.mechanics.numeric import ExplicitEquations, ImplicitEquations, NumericEquations, numeric_equations
from appell.models.bicycle import WhippleBicycle
from appell.models.rolling_disc import RollingDisc
from appell.models.unicycle import Unicycle


@pytest.mark.parametrize(("cls", "kind"), [(Unicycle, ExplicitEquations), (WhippleBicycle, ImplicitEquations)])
def test_model_delegates_to_its_equations(cls: type, kind: type) -> None:
    """The model's numerics are its equations' (bit for bit), the form chosen once."""
    model = cls()
    eq = model.equations
    assert isinstance(eq, NumericEquations) and isinstance(eq, kind)
    assert model.form == eq.form == ("explicit" if kind is ExplicitEquations else "implicit")
    assert model.equations is eq  # built once per model
    x = model.complete_configuration(model.operating_point(speed=2.0) + 0.01)
    u = np.linspace(0.1, 0.2, model.n_inputs)
    np.testing.assert_array_equal(model.rhs(x, u), eq.rhs(x, u, model.p))
    A, B = model.jacobian(x, u)
    A2, B2 = eq.jacobian(x, u, model.p)
    np.testing.assert_array_equal(A, A2)
    np.testing.assert_array_equal(B, B2)
    np.testing.assert_array_equal(model.mass_matrix(x), eq.mass_matrix(x, model.p))
    assert eq.n_holonomic == (1 if cls is WhippleBicycle else 0)


def test_numeric_equations_picks_the_form_from_the_functions() -> None:
    """The one place where the form picks the implementation."""
    explicit = Unicycle()
    implicit = WhippleBicycle()
    made = numeric_equations(explicit._functions(), explicit._assemble, 6, 3)
    assert isinstance(made, ExplicitEquations) and made.n_sigma == 6 and made.n_inputs == 3
    assert isinstance(numeric_equations(implicit._functions(), implicit._assemble, 3, 2), ImplicitEquations)


def test_explicit_equations_without_generated_jacobians_use_the_complex_step() -> None:
    """Without the generated derivatives (as AppellMethod's code), the Jacobian is the complex step's.

    The complex step on the complex-safe core agrees with the symbolic Jacobians to round-off.
    """
    from appell.mechanics.codegen import method_numerics

    method, _psyms = RollingDisc.build()
    num = method_numerics(method)
    eq = num["equations"]
    assert isinstance(eq, ExplicitEquations) and eq.jacobians is None
    model = RollingDisc()
    p = np.array([model.params[str(s)] for s in num["params"]])
    # the method's state order is the model's (checked by the derivation)
    x = model.operating_point(speed=1.3) + np.linspace(0.01, 0.05, model.n_states)
    u = np.zeros(model.n_inputs)
    A, B = eq.jacobian(x, u, p)
    A_model, B_model = model.jacobian(x, u)
    np.testing.assert_allclose(A, A_model, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(B, B_model, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(eq.rhs(x, u, p), model.rhs(x, u), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("cls", [Unicycle, WhippleBicycle])
def test_appell_method_and_model_share_the_interface(cls: type) -> None:
    """AppellMethod.numeric_rhs evaluates NumericEquations of the same form as the model's."""
    method, psyms = cls.build()
    num = method._numeric()
    model = cls()
    assert isinstance(num["equations"], NumericEquations)
    assert num["equations"].form == model.form
    params = {psyms[p.name]: model.params[p.name] for p in cls.parameters}
    x = model.complete_configuration(model.operating_point(speed=2.0) + 0.01)
    np.testing.assert_allclose(method.numeric_rhs(x, params), model.rhs(x), rtol=1e-11, atol=1e-11)


def test_kernel_source_is_its_own_object() -> None:
    """codegen.kernel gives the model's kernel source and variant (what Model.rhs_kernel_* return)."""
    kernel = model_kernel(Unicycle)
    assert isinstance(kernel, KernelSource)
    assert kernel.source == Unicycle.rhs_kernel_source() and "def rhs(x, u, p, out):" in kernel.source
    assert kernel.variant == Unicycle.rhs_kernel_variant() == "ldlt"
    assert model_kernel(WhippleBicycle).variant == "implicit"
