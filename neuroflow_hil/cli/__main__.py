from neuroflow_hil.cli import main

main()
