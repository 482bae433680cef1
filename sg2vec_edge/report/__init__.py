"""Reports built from profile files: the paper's comparison table (``table``), the
figures of profiles (``figures``) and their files (``figure_files``), and what a
quoted figure was measured with, so that it cannot outlive its export (``facts``)."""
