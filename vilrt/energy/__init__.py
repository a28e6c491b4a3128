"""Energy from OBD-II signals (paper section "OBD-II energy measurement methods"):
ICEV fuel (``fuel``: eqs. fuelest, mafcorrdef) and BEV battery energy (``battery``: eq. ebattery)."""
