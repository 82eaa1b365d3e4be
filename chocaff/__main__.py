from chocaff.cli import main

main()
