"""Floor 4, identification: excitation plans, flight logs, the coefficient fit, fin-chart fits."""
