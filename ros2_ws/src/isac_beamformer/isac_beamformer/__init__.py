"""Channel model, per-slot SCA+SDR ISAC beamforming (paper P2.5, Prop. 1), the beamformer service node and the sensing monitor."""
