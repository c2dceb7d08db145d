"""nervo.host.bodies: body manifests, a thesis body's or a servo body's, read and checked."""
