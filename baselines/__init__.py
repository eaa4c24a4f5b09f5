"""Reference LSTM and Transformer IMU-bias predictors for HelmetPoser (paper Section II-C, IV)."""
