// A WebSocket server that refuses a client's first subscription as foxglove-sdk's race does,
// for tests/test_foxglove.py (the client's answer to it).
//
//   node refusing_server.js      prints "listening PORT", serves one client, then exits
//
// It advertises one std_msgs/msg/Float64 channel (id 7, topic /x). The first subscription to
// it gets the status "Unknown channel ID: 7"; the next one gets the CDR messages 1.5, 2.5, 3.5
// (log times 1, 2, 3 ns), then the server closes the connection.
"use strict";

const { WebSocketServer } = require("ws");

const CHANNEL = { id: 7, topic: "/x", encoding: "cdr", schemaName: "std_msgs/msg/Float64",
  schema: "float64 data\n", schemaEncoding: "ros2msg" };
const VALUES = [1.5, 2.5, 3.5];

const server = new WebSocketServer({ port: 0, host: "127.0.0.1",
  handleProtocols: (protocols) => (protocols.has("foxglove.sdk.v1") ? "foxglove.sdk.v1" : false) });
server.on("listening", () => console.log(`listening ${server.address().port}`));
server.on("connection", (socket) => {
  let refused = false;
  socket.send(JSON.stringify({ op: "serverInfo", name: "refusing", capabilities: [],
    supportedEncodings: ["cdr"] }));
  socket.send(JSON.stringify({ op: "advertise", channels: [CHANNEL] }));
  socket.on("message", (data) => {
    const message = JSON.parse(data.toString());
    if (message.op !== "subscribe") return;
    for (const { id, channelId } of message.subscriptions) {
      if (!refused) {
        refused = true;
        socket.send(JSON.stringify({ op: "status", level: 2, message: `Unknown channel ID: ${channelId}` }));
        continue;
      }
      VALUES.forEach((value, k) => {
        const frame = Buffer.alloc(1 + 4 + 8 + 12);
        frame.writeUInt8(0x01, 0); // messageData
        frame.writeUInt32LE(id, 1);
        frame.writeBigUInt64LE(BigInt(k + 1), 5);
        frame.set([0x00, 0x01, 0x00, 0x00], 13); // CDR little-endian header
        frame.writeDoubleLE(value, 17);
        socket.send(frame);
      });
      socket.close(1000);
      server.close();
    }
  });
});
