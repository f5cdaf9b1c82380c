"""Shared test helpers."""

import difffun as df

TIGHT = df.SolverOptions(rtol=1e-10, atol=1e-10)


def paper_plan(case, **kw):
    params, v0 = df.paper_case(case)
    return df.plan(params, v0, df.ConstantDeceleration(0.25), **kw)
