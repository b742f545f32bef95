"""One small function per paper table/figure; each writes a results file and a table/figure."""
