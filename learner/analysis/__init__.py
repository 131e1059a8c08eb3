"""Analysis of trained policies: action spectra (Appendix E) and effective decision depth statistics."""
