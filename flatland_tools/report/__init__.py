"""Reports: paper-layout tables, reward curves, film strips and episode videos."""
