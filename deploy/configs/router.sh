#!/bin/sh
# The plant's zenoh router (the eclipse-zenoh wheel in router mode; no zenohd needed). Run one per
# router host; the second router connects to the first so that gateways on either see every site.
#   router host 1:  deploy/configs/router.sh
#   router host 2:  deploy/configs/router.sh --connect tcp/192.168.10.2:7447
exec bearing-monitor router --listen tcp/0.0.0.0:7447 "$@"
