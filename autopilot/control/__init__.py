"""Control laws: attitude (BS, SMC, BSMC1, BSMC2; paper section 3.2) and velocity (CLF,
section 3.3)."""
