"""Authentication and access control of a cluster (``docs/security.md``).

* ``identities``: who may connect (roles, names, certificate common names);
* ``acl``: the Zenoh ``access_control`` object of a deployment (pure);
* ``certs``: the local CA and every identity's key and certificate;
* ``zconfig``: the Zenoh configs of a router (TLS listen + ACL) and of a client;
* ``bundle``: writes all of it into one folder (``aatc certs``).
"""
