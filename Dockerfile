# The dagmap tool in a container (deploy/k8s/): the binary, with the default model embedded in
# it, plus the bundled model folders for --model.
#
#   docker build -t dagmap:0.1.0 .
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo install --path crates/dagmap --locked --root /opt/dagmap

FROM debian:bookworm-slim
RUN useradd --create-home --uid 10001 dagmap
COPY --from=build /opt/dagmap/bin/dagmap /usr/local/bin/dagmap
COPY models /opt/dagmap/models
ENV DAGMAP_MODEL=/opt/dagmap/models/cpu-roi-events-ens
USER dagmap
ENTRYPOINT []
CMD ["dagmap", "--help"]
