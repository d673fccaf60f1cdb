"""Speed and scale benchmarks of ism_robot against peer implementations (``python -m benchmarks``)."""
