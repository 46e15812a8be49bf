"""The estimator: LED spot extraction and multi-camera space resection."""
