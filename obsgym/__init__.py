"""obsgym: Gymnasium environments and analytic baselines for learned state estimators."""
