#!/bin/sh
# The router with mutual TLS and per-site access control: gateways (by certificate CN) write only under
# their own site's keys, readers (dashboards, `bearing-monitor alerts`) only read.
exec bearing-monitor router --listen tls/0.0.0.0:7448 \
    --tls-ca /etc/bearing-monitor/pki/ca.pem \
    --tls-cert /etc/bearing-monitor/pki/router1.pem \
    --tls-key /etc/bearing-monitor/pki/router1.key \
    --gateway gw-north-1=north --gateway gw-south-1=south --gateway gw-east-1=east \
    --reader control-room "$@"
