//! Stage 4b: displacement series become galloping parameters (FFT frequency, amplitude, spacing, ADF, uncertainty)
