// Foxglove's reference client (@foxglove/ws-protocol) and ROS 2 decoders, for tests/test_foxglove.py.
//
//   node client.js ws://127.0.0.1:PORT /auv/odometry /cage/odometry
//   node client.js ws://127.0.0.1:PORT '*'          (every channel: counts only, benchmarks/)
//
// Connects, prints one JSON line {"event": "advertised", ...} for every advertise message,
// subscribes to the named topics when they are advertised ({"event": "subscribed"} once all
// are, {"event": "received"} once each has 100 messages; a subscription the server refuses as
// "Unknown channel ID" is sent again), decodes every message with the channel's ros2msg schema (CDR), and when the server
// closes the connection prints {"event": "summary", ...}: per named (Odometry) topic the header
// stamps, the log times and pose.pose.position.z of what it received; per topic the count and
// the first and last log time; the server times announced; its status messages and the
// subscriptions sent again.
"use strict";

const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const WebSocket = require("ws");

// foxglove-sdk servers speak "foxglove.sdk.v1" (the current app offers it); the messages are
// those of the ws-protocol spec, which FoxgloveClient implements.
const SUBPROTOCOL = "foxglove.sdk.v1";

const [url, ...wanted] = process.argv.slice(2);
if (!url || wanted.length === 0) {
  console.error("usage: node client.js URL TOPIC...");
  process.exit(2);
}
const print = (object) => process.stdout.write(JSON.stringify(object) + "\n");

const client = new FoxgloveClient({ ws: new WebSocket(url, [SUBPROTOCOL]) });
const subscriptions = new Map(); // subscription id -> {topic, reader}
const everything = wanted.length === 1 && wanted[0] === "*";
const received = everything ? {} : Object.fromEntries(wanted.map((t) => [t, { stamp_ns: [], log_ns: [], z: [] }]));
const counts = {}; // topic -> {count, first_log_ns, last_log_ns}
const times = [];
let serverInfo = null;
const errors = [];
let announced = false;
let enough = false;
const advertisedWanted = new Map(); // named topic -> its channel, as advertised
const ENOUGH = 100; // messages on every named topic: the "received" event
const statuses = []; // the server's status messages, {level, message}
let resubscribed = 0; // subscriptions sent again after an "Unknown channel ID" status
const RESUBSCRIBE_DELAY_MS = 20;

const subscribe = (channel) => {
  const reader = new MessageReader(parse(channel.schema, { ros2: true }));
  subscriptions.set(client.subscribe(channel.id), { topic: channel.topic, reader, channel });
};

client.on("serverInfo", (info) => { serverInfo = info; });
client.on("status", (status) => {
  statuses.push({ level: status.level, message: status.message });
  // foxglove-sdk (0.30.3, and its main branch) sends a channel's advertisement before it
  // records the channel for the client: a subscription sent at once can come back
  // "Unknown channel ID". The channel is known a moment later: subscribe to it again.
  const match = /Unknown channel ID: (\d+)/.exec(status.message);
  if (!match) return;
  for (const [id, subscription] of subscriptions) {
    if (subscription.channel.id !== Number(match[1])) continue;
    subscriptions.delete(id);
    resubscribed += 1;
    setTimeout(() => subscribe(subscription.channel), RESUBSCRIBE_DELAY_MS);
  }
});
client.on("time", (event) => { times.push(Number(event.timestamp)); });
client.on("error", (error) => { errors.push(String(error && error.message ? error.message : error)); });
client.on("advertise", (channels) => {
  print({ event: "advertised", channels: channels.map((c) => ({
    topic: c.topic, encoding: c.encoding, schemaName: c.schemaName, schemaEncoding: c.schemaEncoding })) });
  if (everything) {
    channels.forEach(subscribe);
    return;
  }
  for (const channel of channels) {
    if (wanted.includes(channel.topic)) advertisedWanted.set(channel.topic, channel);
  }
  // once every named topic is advertised, subscribe in the order named (a lockstep graph
  // that starts on the last one's subscription then has the others already)
  if (!announced && wanted.every((t) => advertisedWanted.has(t))) {
    announced = true;
    wanted.forEach((t) => subscribe(advertisedWanted.get(t)));
    print({ event: "subscribed", topics: wanted });
  }
});
client.on("message", (event) => {
  const subscription = subscriptions.get(event.subscriptionId);
  if (subscription === undefined) return; // a refused subscription's id
  const message = subscription.reader.readMessage(event.data);
  const log = Number(event.timestamp);
  const count = counts[subscription.topic] || (counts[subscription.topic] = { count: 0, first_log_ns: log });
  count.count += 1;
  count.last_log_ns = log;
  const out = received[subscription.topic];
  if (out === undefined) return;
  out.stamp_ns.push(message.header.stamp.sec * 1e9 + message.header.stamp.nanosec);
  out.log_ns.push(log);
  out.z.push(message.pose.pose.position.z);
  if (!enough && Object.values(received).every((r) => r.z.length >= ENOUGH)) {
    enough = true;
    print({ event: "received", count: ENOUGH });
  }
});
client.on("close", (event) => {
  // exit once the line is written: a pipe takes it in pieces, and exit() would cut it at 64 KiB
  const summary = {
    event: "summary", serverInfo, received, counts, times, errors, statuses, resubscribed,
    closeCode: event && event.code,
  };
  process.stdout.write(JSON.stringify(summary) + "\n", () => process.exit(0));
});
