"""Process supervision: the one mission runner (children, monitor, completion, teardown)
and the network-namespace topology the multi-host runner builds."""
