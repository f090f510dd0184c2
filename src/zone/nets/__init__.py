"""The networks: ``maze`` (the maze students' and PAIRED teacher's, PAIRED's architecture),
``lstm`` (the LSTM cell with its hand-written backward pass that ``maze`` runs) and ``mlp``
(the Gaussian MLP policies of the goal worlds and domains)."""
