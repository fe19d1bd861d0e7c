"""analysis: model metrics (AMSE, ACC), intelligibility scores (C_A, C_N, C_S, C_V),
confusions, statistics, reports, figures and the model-quality regression check."""
