"""The paper's experiments (Figs. 1-3 with their claims) and independent peer loops."""
