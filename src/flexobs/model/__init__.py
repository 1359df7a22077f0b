"""The paper's plant and observer models: parameters, the state-space models of Appendix A,
their delayed zero-order-hold discretisation, the observer variants and the fit metric."""
