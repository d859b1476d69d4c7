using System;
using System.Collections.Generic;
using System.IO;
using System.Text;
using Newtonsoft.Json;
using Newtonsoft.Json.Linq;

namespace Bcssn.Sim.Protocol
{
    /// <summary>
    /// The framing of every message (unity_protocol/codec.py), all integers little-endian:
    /// <code>
    /// offset 0    4 bytes  magic "BCSN"
    /// offset 4    u32      H = header length in bytes
    /// offset 8    H bytes  UTF-8 JSON {"type": kind, "body": {...}, "arrays": [{"dtype","shape","offset","nbytes"}]}
    /// offset 8+H           array bytes, concatenated; "offset" counts from here
    /// </code>
    /// Array fields appear in the body as {"$array": i}. The encoder's bytes equal the Python encoder's.
    /// </summary>
    public static class Codec
    {
        /// <summary>The 4-byte magic.</summary>
        public static readonly byte[] Magic = Encoding.ASCII.GetBytes("BCSN");

        /// <summary>Default largest message accepted by <see cref="Decode"/>, bytes.</summary>
        public const int DefaultMaxMessageBytes = 8 * 1024 * 1024;

        private const int PreambleSize = 8;

        /// <summary>Serialises <paramref name="message"/> to wire bytes.</summary>
        /// <exception cref="ProtocolException">NonFinite for a NaN/infinite number or array element; Invalid for a missing required field.</exception>
        public static byte[] Encode(Message message)
        {
            var arrays = new List<WireArray>();
            var text = new StringWriter(System.Globalization.CultureInfo.InvariantCulture);
            var body = new WireWriter(text, arrays);
            JsonTextWriter json = body.Json;
            json.WriteStartObject();
            json.WritePropertyName("type");
            json.WriteRawValue(PythonJson.QuoteString(message.Kind));
            json.WritePropertyName("body");
            json.WriteStartObject();
            message.WriteFields(body);
            json.WriteEndObject();
            json.WritePropertyName("arrays");
            json.WriteStartArray();
            long offset = 0;
            var blobs = new List<byte[]>();
            for (int i = 0; i < arrays.Count; i++)
            {
                byte[] bytes = FiniteBytes(arrays[i], i);
                WriteArrayEntry(json, arrays[i], offset, bytes.Length);
                blobs.Add(bytes);
                offset += bytes.Length;
            }
            json.WriteEndArray();
            json.WriteEndObject();
            json.Flush();

            byte[] header = Encoding.UTF8.GetBytes(text.ToString());
            var output = new MemoryStream(PreambleSize + header.Length + (int)offset);
            output.Write(Magic, 0, Magic.Length);
            output.Write(UInt32LittleEndian((uint)header.Length), 0, 4);
            output.Write(header, 0, header.Length);
            foreach (byte[] blob in blobs) output.Write(blob, 0, blob.Length);
            return output.ToArray();
        }

        /// <summary>Parses wire bytes into a message (Observation, MapMessage, WorldHello, ServerInfo, ActionMessage, EpisodeEnd or ErrorMessage).</summary>
        /// <exception cref="VersionMismatchException">The sender speaks another protocol major version.</exception>
        /// <exception cref="ProtocolException">Any other failure, with a code and, when known, the field.</exception>
        public static Message Decode(byte[] data, int maxBytes = DefaultMaxMessageBytes)
        {
            if (data == null) throw new ArgumentNullException(nameof(data));
            if (data.Length > maxBytes)
                throw new ProtocolException(ErrorCode.Oversized, "message of " + data.Length + " bytes exceeds the limit of " + maxBytes);
            int headerLength;
            JObject header = ReadHeader(data, out headerLength);
            var body = header["body"] as JObject;
            if (body == null) throw new ProtocolException(ErrorCode.Malformed, "header has no 'body' object", "body");
            JToken version = body["protocol_version"];
            if (version == null) throw new ProtocolException(ErrorCode.Invalid, "missing protocol_version", "protocol_version");
            WireVersion.CheckCompatible(version.Type == JTokenType.String ? version.Value<string>() : version.ToString());
            List<WireArray> arrays = ReadArrays(header["arrays"], data, PreambleSize + headerLength);
            string type = header["type"] != null && header["type"].Type == JTokenType.String ? header["type"].Value<string>() : null;
            Func<WireReader, Message> read;
            if (type == null || !Message.Readers.TryGetValue(type, out read))
                throw new ProtocolException(ErrorCode.Malformed, "unknown message type '" + type + "'", "type");
            return read(new WireReader(body, "", arrays));
        }

        /// <summary>Decodes and requires a message of type <typeparamref name="T"/>.</summary>
        /// <exception cref="ProtocolException">Malformed when another type arrived, or any decoding failure.</exception>
        public static T Decode<T>(byte[] data, int maxBytes = DefaultMaxMessageBytes) where T : Message
        {
            Message message = Decode(data, maxBytes);
            var typed = message as T;
            if (typed == null)
                throw new ProtocolException(ErrorCode.Malformed, "expected " + typeof(T).Name + ", got '" + message.Kind + "'", "type");
            return typed;
        }

        /// <summary>The header "type" without validating the body; null when the framing is broken.</summary>
        public static string PeekType(byte[] data)
        {
            try
            {
                int headerLength;
                JToken type = ReadHeader(data, out headerLength)["type"];
                return type != null && type.Type == JTokenType.String ? type.Value<string>() : null;
            }
            catch (ProtocolException)
            {
                return null;
            }
        }

        private static JObject ReadHeader(byte[] data, out int headerLength)
        {
            if (data.Length < PreambleSize)
                throw new ProtocolException(ErrorCode.Malformed, "message of " + data.Length + " bytes is shorter than the preamble");
            for (int i = 0; i < Magic.Length; i++)
                if (data[i] != Magic[i])
                    throw new ProtocolException(ErrorCode.Malformed, "bad magic, expected 'BCSN'");
            long length = data[4] | (long)data[5] << 8 | (long)data[6] << 16 | (long)data[7] << 24;
            if (PreambleSize + length > data.Length)
                throw new ProtocolException(ErrorCode.Malformed, "header length " + length + " runs past the message end");
            headerLength = (int)length;
            try
            {
                string text = new UTF8Encoding(false, true).GetString(data, PreambleSize, headerLength);
                var reader = new JsonTextReader(new StringReader(text)) { DateParseHandling = DateParseHandling.None, FloatParseHandling = FloatParseHandling.Double };
                var header = JToken.ReadFrom(reader) as JObject;
                if (header == null) throw new ProtocolException(ErrorCode.Malformed, "header is not a JSON object");
                return header;
            }
            catch (DecoderFallbackException e)
            {
                throw new ProtocolException(ErrorCode.Malformed, "header is not UTF-8: " + e.Message);
            }
            catch (JsonException e)
            {
                throw new ProtocolException(ErrorCode.Malformed, "header is not JSON: " + e.Message);
            }
        }

        private static List<WireArray> ReadArrays(JToken table, byte[] data, int tailStart)
        {
            var arrays = new List<WireArray>();
            if (table == null) return arrays;
            var entries = table as JArray;
            if (entries == null) throw new ProtocolException(ErrorCode.Malformed, "'arrays' is not a list", "arrays");
            long tailLength = data.Length - tailStart;
            for (int i = 0; i < entries.Count; i++)
            {
                string field = "arrays." + i;
                var entry = entries[i] as JObject;
                WireDType dtype;
                JArray shapeTokens = entry != null ? entry["shape"] as JArray : null;
                if (entry == null || entry["dtype"] == null || !WireEnum.TryParse(entry["dtype"].ToString(), out dtype) || shapeTokens == null
                    || entry["offset"] == null || entry["offset"].Type != JTokenType.Integer || entry["nbytes"] == null || entry["nbytes"].Type != JTokenType.Integer)
                    throw new ProtocolException(ErrorCode.Malformed, "array entry " + i + " needs dtype (float32, uint8 or int32), shape, offset, nbytes", field);
                var shape = new int[shapeTokens.Count];
                long expected = WireArray.ItemSizeOf(dtype);
                for (int d = 0; d < shape.Length; d++)
                {
                    if (shapeTokens[d].Type != JTokenType.Integer || shapeTokens[d].Value<long>() < 0 || shapeTokens[d].Value<long>() > int.MaxValue)
                        throw new ProtocolException(ErrorCode.Malformed, "array " + i + " has a bad shape", field);
                    shape[d] = shapeTokens[d].Value<int>();
                    expected *= shape[d];
                }
                long offset = entry["offset"].Value<long>(), nbytes = entry["nbytes"].Value<long>();
                if (nbytes != expected || offset < 0 || offset + nbytes > tailLength)
                    throw new ProtocolException(ErrorCode.Malformed, "array " + i + " needs " + expected + " bytes at offset " + offset + "; declared " + nbytes + ", tail has " + tailLength, field);
                WireArray array = WireArray.FromLittleEndianBytes(dtype, shape, data, tailStart + (int)offset, (int)nbytes);
                if (!AllFinite(array)) throw new ProtocolException(ErrorCode.NonFinite, "array " + i + " contains NaN or infinity", field);
                arrays.Add(array);
            }
            return arrays;
        }

        private static void WriteArrayEntry(JsonTextWriter json, WireArray array, long offset, long nbytes)
        {
            json.WriteStartObject();
            json.WritePropertyName("dtype");
            json.WriteRawValue(PythonJson.QuoteString(WireEnum.ToWire(array.DType)));
            json.WritePropertyName("shape");
            json.WriteStartArray();
            foreach (int extent in array.Shape) json.WriteRawValue(extent.ToString(System.Globalization.CultureInfo.InvariantCulture));
            json.WriteEndArray();
            json.WritePropertyName("offset");
            json.WriteRawValue(offset.ToString(System.Globalization.CultureInfo.InvariantCulture));
            json.WritePropertyName("nbytes");
            json.WriteRawValue(nbytes.ToString(System.Globalization.CultureInfo.InvariantCulture));
            json.WriteEndObject();
        }

        private static byte[] FiniteBytes(WireArray array, int index)
        {
            if (!AllFinite(array)) throw new ProtocolException(ErrorCode.NonFinite, "array " + index + " contains NaN or infinity", "arrays." + index);
            return array.ToLittleEndianBytes();
        }

        private static bool AllFinite(WireArray array)
        {
            var floats = array as Float32Array;
            if (floats == null) return true;
            foreach (float v in floats.Values)
                if (float.IsNaN(v) || float.IsInfinity(v)) return false;
            return true;
        }

        private static byte[] UInt32LittleEndian(uint value)
        {
            return new[] { (byte)value, (byte)(value >> 8), (byte)(value >> 16), (byte)(value >> 24) };
        }
    }
}
